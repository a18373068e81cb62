"""Typed config sections: frozen pydantic models built from plain mappings and written back to them.

A section is a :class:`Section` subclass whose annotated fields carry the type, the bounds (``Field(ge=1)``,
``Literal[...]``) and the default, and whose attribute docstrings document the key (they make
docs/CONFIG.md). Validation is strict (no ``"3"`` for 3, no 1 for true) except that lists are read as
tuples; a check pydantic cannot state is a validator next to the field. Every refusal is one line naming
the dotted key, the value and what was expected (:func:`describe` words it from the annotation), and an
unknown key comes with the closest valid one. A section cannot change after it is built: ``replace``
makes a new one, checked again.

Adding a key is one annotated field with its default and docstring.
"""

from __future__ import annotations

import difflib
import types
import typing
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, TypeVar, overload

import annotated_types as at
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, Strict, ValidationError
from pydantic.fields import FieldInfo

S = TypeVar("S", bound="Section")


class Expect:
    """Field metadata: how an error message (and the config reference) words what the key takes."""

    def __init__(self, text: str) -> None:
        self.text = text

    def __repr__(self) -> str:
        return f"Expect({self.text!r})"


def _str_of_path(value: Any) -> Any:
    return str(value) if isinstance(value, Path) else value


def _one_as_list(value: Any) -> Any:
    return [value] if isinstance(value, (str, Path, int)) and not isinstance(value, bool) else value


# the field types the sections share
Name = Annotated[str, BeforeValidator(_str_of_path), Field(min_length=1)]
Names = Annotated[tuple[Name, ...], Strict(False), BeforeValidator(_one_as_list)]
Number = Annotated[float, Field(allow_inf_nan=False)]
Fraction = Annotated[float, Field(ge=0.0, le=1.0)]


class Section(BaseModel):
    """Base of the config sections: ``from_dict`` / ``to_dict`` / ``replace``; errors are one line."""

    model_config = ConfigDict(frozen=True, extra="forbid", strict=True, use_attribute_docstrings=True)
    prefix: ClassVar[str] = ""  # the section's dotted key in a Config ("model"), for messages

    def __init__(self, **data: Any) -> None:
        try:
            super().__init__(**data)
        except ValidationError as exc:
            raise ValueError(one_line(type(self), data, exc, "", self.prefix)) from None

    @classmethod
    def from_dict(
        cls: type[S], data: Mapping[str, Any] | None, source: str = "config", prefix: str | None = None
    ) -> S:
        """Build from a (nested) mapping; missing keys keep their defaults, an unknown key raises ValueError
        naming ``source`` and the dotted key (``prefix.key``) with the closest valid one."""
        data = {} if data is None else data
        prefix = cls.prefix if prefix is None else prefix
        if not isinstance(data, Mapping):
            raise ValueError(f"{source}: {prefix or 'the config'!r} must be a mapping of keys, got {data!r}")
        try:
            return cls.model_validate(dict(data))
        except ValidationError as exc:
            raise ValueError(one_line(cls, data, exc, source, prefix)) from None

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON/YAML types: dicts, lists, str, numbers, bool, None."""
        return self.model_dump(mode="json")

    def replace(self: S, **changes: Any) -> S:
        """A copy with ``changes`` applied, checked again."""
        return type(self).from_dict({**dict(self), **changes}, source=type(self).__name__)


def suggest(key: str, options: Iterable[str]) -> str:
    """``"; did you mean 'x'? (valid: a, b, x)"`` for an unknown ``key``."""
    options = sorted(map(str, options))
    close = difflib.get_close_matches(str(key), options, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"{hint} (valid: {', '.join(options)})"


def section_of(annotation: Any) -> type[Section] | None:
    """The Section class a field holds, or None for a value (a free-form dict included)."""
    return annotation if isinstance(annotation, type) and issubclass(annotation, Section) else None


def _is_free_form(annotation: Any) -> bool:
    return typing.get_origin(annotation) in (dict, Mapping) or annotation in (dict, Mapping)


# ---------------------------------------------------------------- one-line messages


def one_line(cls: type[Section], data: Any, exc: ValidationError, source: str, prefix: str) -> str:
    """The first error of ``exc`` (validating ``data`` as ``cls``) as one line naming the dotted key."""
    error = exc.errors(include_url=False)[0]
    loc = tuple(error["loc"])
    path, owner, field = _field_at(cls, loc)
    key = ".".join(str(part) for part in (*([prefix] if prefix else []), *path))
    where = f"{source}: " if source else ""
    if error["type"] == "extra_forbidden":
        key = f"{key}.{loc[-1]}" if key else str(loc[-1])
        return f"{where}unknown key {key!r}{suggest(str(loc[-1]), owner.model_fields)}"
    if field is None:  # a check across keys, worded where it is made
        return where + _reason(error)
    value = _lookup(data, path, error["input"])
    if error["type"] == "value_error":  # a validator's words; those of a shared check name the key already
        reason = _reason(error)
        return where + (reason if reason.startswith(f"{key}=") else f"{key}={value!r}: {reason}")
    return f"{where}{key}={value!r}: expected {describe(field.annotation, field.metadata)}"


def _reason(error: Mapping[str, Any]) -> str:
    ctx = error.get("ctx") or {}
    return str(ctx["error"]) if "error" in ctx else str(error["msg"])


def _field_at(cls: type[Section], loc: Sequence[Any]) -> tuple[tuple[Any, ...], type[Section], Any]:
    """(path to the field, the section that has it, its FieldInfo) for an error location; the section
    itself and None when ``loc`` ends at a section (an unknown key or a check across keys)."""
    owner: type[Section] = cls
    path: tuple[Any, ...] = ()
    for part in loc:
        field = owner.model_fields.get(part) if isinstance(part, str) else None
        if field is None:
            return path, owner, None
        path = (*path, part)
        inner = section_of(field.annotation)
        if inner is None:
            return path, owner, field
        owner = inner
    return path, owner, None


def _lookup(data: Any, path: Sequence[Any], default: Any) -> Any:
    """The value the user gave at ``path`` (the whole list, not the failing item)."""
    for part in path:
        if isinstance(data, Mapping) and part in data:
            data = data[part]
        elif isinstance(data, BaseModel) and hasattr(data, str(part)):
            data = getattr(data, str(part))
        else:
            return default
    return data


def describe(annotation: Any, metadata: Sequence[Any] = ()) -> str:
    """What a field of type ``annotation`` (with pydantic ``metadata``) takes, in words."""
    if typing.get_origin(annotation) is Annotated:
        base, *extra = typing.get_args(annotation)
        flat = [m for item in extra for m in (item.metadata if isinstance(item, FieldInfo) else [item])]
        return describe(base, (*metadata, *flat))
    for item in metadata:
        if isinstance(item, Expect):
            return item.text
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        text = " or ".join(describe(a, metadata) for a in rest)
        return f"null or {text}" if len(rest) < len(args) else text
    if annotation is bool:
        return "true or false"
    if origin is Literal:
        return "one of " + ", ".join(map(repr, args))
    if annotation is int:
        return "an integer" + _bounds(metadata)
    if annotation is float:
        return "a finite number" + _bounds(metadata)
    if annotation is str:
        return "a non-empty string"
    if origin is tuple:
        item = describe(args[0])
        return f"a list, each {item}" if args[-1] is Ellipsis else f"{len(args)} items, each {item}"
    if section_of(annotation) is not None:
        return f"a mapping of {annotation.__name__} settings"
    if _is_free_form(annotation):
        return "a mapping"
    return getattr(annotation, "__name__", str(annotation))


def _bounds(metadata: Sequence[Any]) -> str:
    low = high = None
    for item in metadata:
        if isinstance(item, (at.Ge, at.Gt)):
            low = (">=" if isinstance(item, at.Ge) else ">", item.ge if isinstance(item, at.Ge) else item.gt)
        if isinstance(item, (at.Le, at.Lt)):
            high = ("<=" if isinstance(item, at.Le) else "<", item.le if isinstance(item, at.Le) else item.lt)
    if low and high:
        left, right = "[" if low[0] == ">=" else "(", "]" if high[0] == "<=" else ")"
        return f" in {left}{low[1]}, {high[1]}{right}"
    bound = low or high
    return f" {bound[0]} {bound[1]}" if bound else ""


# ---------------------------------------------------------------- keys of files and overrides


def check_keys(cls: type[Section], data: Any, source: str, prefix: str = "") -> None:
    """Raise ValueError naming ``source`` and the dotted key for a key of ``data`` that section ``cls``
    (or a section nested in it) does not have; values are not checked (a file may hold part of a config)."""
    if not isinstance(data, Mapping):
        raise ValueError(f"{source}: {prefix or 'the config'!r} must be a mapping of keys, got {data!r}")
    fields = cls.model_fields
    for key, value in data.items():
        dotted = f"{prefix}.{key}" if prefix else str(key)
        if key not in fields:
            raise ValueError(f"{source}: unknown key {dotted!r}{suggest(key, fields)}")
        inner = section_of(fields[key].annotation)
        if inner is not None and value is not None:
            check_keys(inner, value, source, dotted)


def check_dotted_key(cls: type[Section], keys: Sequence[str]) -> str | None:
    """Why ``keys`` (a dotted path) names no settable value of section ``cls``, or None when it does."""
    node: Any = cls
    for depth, key in enumerate(keys):
        where = ".".join(keys[:depth]) or "the top level"
        if section_of(node) is None:
            return None if _is_free_form(node) else f"{'.'.join(keys[:depth])!r} has no keys"
        fields = node.model_fields
        if key not in fields:
            return f"unknown key {key!r} in {where}{suggest(key, fields)}"
        node = fields[key].annotation
    if section_of(node) is not None:
        return f"{'.'.join(keys)!r} is a section; set one of {sorted(node.model_fields)}"
    return None


def set_dotted(data: dict[str, Any], keys: Sequence[str], value: Any) -> None:
    """``data[k0][k1]... = value`` in a nested dict, creating the dicts on the way."""
    for key in keys[:-1]:
        child = data.get(key)
        if not isinstance(child, dict):
            child = data[key] = {}
        data = child
    data[keys[-1]] = value


def merge(base: Mapping[str, Any], update: Mapping[str, Any]) -> dict[str, Any]:
    """``update`` over ``base``, mappings merged key by key, anything else replaced."""
    merged = dict(base)
    for key, value in update.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = merge(merged[key], value)
        else:
            merged[key] = value
    return merged


# ---------------------------------------------------------------- checks of arguments outside the config


def _fail(key: str, value: Any, expected: str) -> ValueError:
    return ValueError(f"{key}={value!r}: expected {expected}")


def check_int(key: str, value: Any, minimum: int | None = None, *, optional: bool = False) -> int | None:
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or (minimum is not None and value < minimum):
        bound = "an integer" if minimum is None else f"an integer >= {minimum}"
        raise _fail(key, value, f"null or {bound}" if optional else bound)
    return value


@overload
def check_ints(
    key: str,
    value: Any,
    length: int | None = None,
    minimum: int = 1,
    *,
    optional: Literal[False] = False,
    what: str = "",
) -> tuple[int, ...]: ...
@overload
def check_ints(
    key: str, value: Any, length: int | None = None, minimum: int = 1, *, optional: bool, what: str = ""
) -> tuple[int, ...] | None: ...


def check_ints(
    key: str,
    value: Any,
    length: int | None = None,
    minimum: int = 1,
    *,
    optional: bool = False,
    what: str = "",
) -> tuple[int, ...] | None:
    """A sequence of integers >= ``minimum`` (exactly ``length`` of them, else at least one), as a tuple."""
    if value is None and optional:
        return None
    ok = isinstance(value, (list, tuple)) and (len(value) == length if length else len(value) >= 1)
    ok = ok and all(isinstance(v, int) and not isinstance(v, bool) and v >= minimum for v in value)
    if not ok:
        what = what or (f"{length} integers >= {minimum}" if length else f"a list of integers >= {minimum}")
        raise _fail(key, value, f"null or {what}" if optional else what)
    return tuple(value)
