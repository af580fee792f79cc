"""Reading configuration files: one typed loader for every TOML file of the project.

Every configuration is a frozen dataclass whose fields carry their type and allowed range
(`Annotated[int, Interval(ge=1, le=1000)]`, from the small `annotated_types` package).
`load(cls, table, source)` validates a parsed TOML table into that dataclass with pydantic in
strict mode: no strings as booleans, no floats as integers, no scalars where a table is
expected, no unknown keys, no value outside its range. A failure is one `DexemgError` line
naming the file, the dotted key, the expected type and the allowed range.

Cross-field rules (a rate ratio that must be whole, a chain pair of equal length) stay in the
dataclasses' `__post_init__`; their errors get the file name prepended here.

pydantic is imported on first use only: the CLI's start-up never pays for it.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import functools
import json
import math
import os
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import annotated_types as at

from dexemg_cli.errors import DexemgError

T = TypeVar("T")
Loc = tuple[str | int, ...]


def read_toml(path: str | os.PathLike[str], what: str) -> dict[str, Any]:
    """Parse a TOML file; `what` names it in errors ("teleop config")."""
    path = Path(path)
    if not path.is_file():
        raise DexemgError(f"{what} {path} does not exist")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise DexemgError(f"{what} {path} is not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise DexemgError(f"{what} {path} is not valid TOML: not a text file") from None
    except OSError as exc:
        raise DexemgError(f"{what} {path} cannot be read: {exc.strerror}") from None


def load(cls: type[T], table: Mapping[str, Any], source: str, where: Loc = ()) -> T:
    """Validate a parsed TOML table into the dataclass `cls`.

    source: names the file (or "command line") in errors; where: the table's dotted position
    in that file, prefixed to keys in errors (("model",) for the [model] table of train.toml).
    """
    _reject_dates(table, source, where)
    from pydantic import ValidationError

    # TOML values are JSON values (dates aside), and pydantic's strict JSON mode is exactly
    # TOML's typing: arrays fill tuples, tables fill dataclasses, integers fill floats.
    text = json.dumps(table, allow_nan=True)
    try:
        # A class is hashable; typeshed's functools.cache wrapper does not accept type[T] as one.
        return _adapter(cls).validate_json(text,  # type: ignore[arg-type]
                                           strict=True, extra="forbid")
    except ValidationError as exc:
        first, *rest = exc.errors()
        # a failed item also fails the length of its list, and a value a union field refuses
        # fails each of its members: neither is another mistake
        first_loc = _walk(cls, tuple(first["loc"]))[0]
        others = {_walk(cls, tuple(e["loc"]))[0] for e in rest}
        more = sum(1 for loc in others if loc != first_loc[:len(loc)])
        raise DexemgError(_message(cls, first, source, where, more)) from None
    except DexemgError as exc:  # a cross-field rule in a __post_init__
        raise DexemgError(f"{source}: {exc}") from None


@functools.cache
def _adapter(cls: type) -> Any:
    from pydantic import TypeAdapter

    return TypeAdapter(cls)


def _reject_dates(value: Any, source: str, loc: Loc) -> None:
    """TOML dates and times fit no configuration field; JSON could not carry them anyway."""
    if isinstance(value, dt.date | dt.time):
        raise DexemgError(f"{source}: {_dotted(loc)} = {value}: no setting takes a date or time")
    if isinstance(value, Mapping):
        for key, item in value.items():
            _reject_dates(item, source, (*loc, key))
    elif isinstance(value, list | tuple):
        for i, item in enumerate(value):
            _reject_dates(item, source, (*loc, i))


# ------------------------------------------------------------------------------ messages
def _message(cls: type, error: Mapping[str, Any], source: str, where: Loc, more: int) -> str:
    loc, annotation, parent = _walk(cls, tuple(error["loc"]))
    key = _dotted((*where, *loc))
    tail = f" (and {more} more error{'s' if more > 1 else ''})" if more else ""
    if error["type"] == "unexpected_keyword_argument":
        names = ", ".join(f.name for f in dataclasses.fields(parent)) if parent else ""
        return f"{source}: unknown key {key}; valid keys here: {names}{tail}"
    expected = describe(annotation)
    if error["type"] == "missing":
        return f"{source}: {key} is missing: expected {expected}{tail}"
    return f"{source}: {key} = {_shown(error.get('input'))}: expected {expected}{tail}"


def _walk(cls: type, loc: Loc) -> tuple[Loc, Any, type | None]:
    """Follow a pydantic error location through the types: (user-facing location, the
    annotation of the field it ends at, the dataclass holding that field)."""
    annotation: Any = cls
    parent: type | None = None
    shown: list[str | int] = []
    for part in loc:
        base, _ = _split(annotation)
        if _is_union(base):  # pydantic tags union members in the location; the field is enough
            break
        origin = typing.get_origin(base)
        if dataclasses.is_dataclass(base) and isinstance(part, str):
            parent = base  # type: ignore[assignment]
            annotation = typing.get_type_hints(base, include_extras=True).get(part)
        elif origin is tuple and isinstance(part, int):
            args = typing.get_args(base)
            annotation = args[0] if len(args) == 2 and args[1] is Ellipsis else (
                args[part] if part < len(args) else None)
        elif origin is dict:
            annotation = typing.get_args(base)[1]
        else:
            break
        shown.append(part)
        if annotation is None:
            break
    return tuple(shown), annotation, parent


def _dotted(loc: Loc) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def _shown(value: Any) -> str:
    if isinstance(value, Mapping):
        return "a table"
    text = _toml(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value == math.inf else (
            "-inf" if value == -math.inf else repr(value)))
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return repr(value)


# ------------------------------------------------------------------------- descriptions
def _split(annotation: Any) -> tuple[Any, tuple[Any, ...]]:
    """`Annotated[X, m1, m2]` → (X, (m1, m2)); anything else → (it, ())."""
    if typing.get_origin(annotation) is typing.Annotated:
        return annotation.__origin__, annotation.__metadata__
    return annotation, ()


def _is_union(tp: Any) -> bool:
    return typing.get_origin(tp) in (typing.Union, types.UnionType)


_NOUNS = {bool: ("true or false", "booleans"), int: ("an integer", "integers"),
          float: ("a number", "numbers"), str: ("a string", "strings")}


def describe(annotation: Any, plural: bool = False) -> str:
    """The expected type and allowed range of a field, in words: "an integer in [1, 1000]"."""
    tp, metadata = _split(annotation)
    if _is_union(tp):
        members = [a for a in typing.get_args(tp) if a is not type(None)]
        return " or ".join(describe(a, plural) for a in members)
    if tp in _NOUNS:
        noun = _NOUNS[tp][plural]
        if tp is str and any(isinstance(m, at.MinLen) and m.min_length > 0 for m in metadata):
            noun = "non-empty strings" if plural else "a non-empty string"
        return noun + _range(metadata)
    generic = _describe_generic(tp, metadata, plural)
    if generic is not None:
        return generic
    if dataclasses.is_dataclass(tp):
        return "tables" if plural else "a table"
    return str(tp)


def _describe_generic(tp: Any, metadata: tuple[Any, ...], plural: bool) -> str | None:
    """`describe` of a Literal, tuple or dict annotation; None for any other type."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is typing.Literal:
        choices = ", ".join(_toml(v) for v in args)
        return f"values from {choices}" if plural else f"one of {choices}"
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return _list_of(describe(args[0], plural=True), metadata)
        if len(set(args)) == 1:
            return f"a list of {len(args)} {describe(args[0], plural=True)}"
        return f"a list of {len(args)} values ({', '.join(describe(a) for a in args)})"
    if origin is dict:
        return f"a table of name = {describe(args[1])}"
    return None


def _number(x: float) -> str:
    if x in (math.tau, -math.tau):
        return "-2π" if x < 0 else "2π"
    if isinstance(x, int) or (float(x).is_integer() and abs(x) < 1e6):
        return str(int(x))
    return f"{x:g}".replace("e+0", "e").replace("e+", "e").replace("e-0", "e-")


def _range(metadata: tuple[Any, ...]) -> str:
    """" in [lo, hi]", " ≥ lo", ... from annotated_types bounds; "" when unbounded."""
    lo = hi = None
    lo_open = hi_open = False
    for m in metadata:
        for name in ("ge", "gt", "le", "lt"):
            value = getattr(m, name, None)
            if value is None:
                continue
            if name in ("ge", "gt"):
                lo, lo_open = value, name == "gt"
            else:
                hi, hi_open = value, name == "lt"
    if lo is not None and hi is not None:
        return (f" in {'(' if lo_open else '['}{_number(lo)}, "
                f"{_number(hi)}{')' if hi_open else ']'}")
    if lo is not None:
        return f" {'>' if lo_open else '≥'} {_number(lo)}"
    if hi is not None:
        return f" {'<' if hi_open else '≤'} {_number(hi)}"
    return ""


def _list_of(items: str, metadata: tuple[Any, ...]) -> str:
    """"a list of numbers", "a non-empty list of tables", "a list of 1 to 16 tables"."""
    lo = next((m.min_length for m in metadata if isinstance(m, at.MinLen | at.Len)), 0)
    hi = next((getattr(m, "max_length", None) for m in metadata
               if isinstance(m, at.MaxLen | at.Len)), None)
    if hi is not None:
        return f"a list of {lo} to {hi} {items}"
    if lo == 1:
        return f"a non-empty list of {items}"
    return f"a list of at least {lo} {items}" if lo else f"a list of {items}"


def numeric_fields(cls: type, prefix: Loc = ()) -> list[tuple[str, Any]]:
    """(dotted name, annotation) of every int/float field under `cls`, for range audits."""
    out: list[tuple[str, Any]] = []
    for name, annotation in typing.get_type_hints(cls, include_extras=True).items():
        out += _numeric(annotation, (*prefix, name))
    return out


def _numeric(annotation: Any, loc: Loc) -> list[tuple[str, Any]]:
    tp, _ = _split(annotation)
    if tp in (int, float):
        return [(_dotted(loc), annotation)]
    if _is_union(tp):
        return [x for a in typing.get_args(tp) if a is not type(None) for x in _numeric(a, loc)]
    origin = typing.get_origin(tp)
    if origin is tuple:
        args = typing.get_args(tp)
        return [x for i, a in enumerate(args) if a is not Ellipsis
                for x in _numeric(a, (*loc, i))]
    if origin is dict:
        return _numeric(typing.get_args(tp)[1], (*loc, "NAME"))
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return numeric_fields(tp, loc)
    return []


def has_range(annotation: Any) -> bool:
    """Whether a numeric field states both bounds of its allowed range."""
    _, metadata = _split(annotation)
    text = _range(metadata)
    return text.startswith(" in ")
