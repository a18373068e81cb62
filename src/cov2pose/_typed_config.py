"""Typed config sections: frozen dataclasses built from plain mappings and written back to them.

A section is a ``@dataclass(frozen=True)`` subclass of :class:`Section` whose fields carry the defaults and
whose ``__post_init__`` checks each field with the ``check_*`` helpers below, next to the definition; a check
names the key and what was expected. Sections nest (a field whose type is a Section); a field typed as a
``dict`` is free-form (checked by its section). Sequences are stored as tuples, so a section cannot change
after it is built: ``replace`` (which checks again) or :func:`with_values` make a new one.

Adding a key is one field plus its check.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import typing
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

S = TypeVar("S", bound="Section")


class Section:
    """Base of the config sections: ``from_dict`` / ``to_dict`` / ``replace``."""

    @classmethod
    def from_dict(
        cls: type[S], data: Mapping[str, Any] | None, source: str = "config", prefix: str = ""
    ) -> S:
        """Build from a (nested) mapping; missing keys keep their defaults, an unknown key raises ValueError
        naming ``source`` and the dotted key (``prefix.key``) with the closest valid one."""
        return from_mapping(cls, {} if data is None else data, source, prefix)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON/YAML types: dicts, lists, str, numbers, bool, None."""
        return to_plain(self)

    def replace(self: S, **changes: Any) -> S:
        """A copy with ``changes`` applied, checked again."""
        return dataclasses.replace(self, **changes)


def suggest(key: str, options: Iterable[str]) -> str:
    """``"; did you mean 'x'? (valid: a, b, x)"`` for an unknown ``key``."""
    options = sorted(map(str, options))
    close = difflib.get_close_matches(str(key), options, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"{hint} (valid: {', '.join(options)})"


def section_fields(cls: type) -> dict[str, Any]:
    """Field name -> resolved type annotation of a dataclass."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _is_section(annotation: Any) -> bool:
    return isinstance(annotation, type) and issubclass(annotation, Section)


def _is_free_form(annotation: Any) -> bool:
    return typing.get_origin(annotation) in (dict, Mapping) or annotation in (dict, Mapping)


def from_mapping(cls: type[S], data: Mapping[str, Any], source: str, prefix: str = "") -> S:
    """``cls(**data)`` with nested sections built from nested mappings; unknown keys are named."""
    check_keys(cls, data, source, prefix)
    types = section_fields(cls)
    values = {
        key: from_mapping(types[key], value, source, f"{prefix}.{key}" if prefix else key)
        if _is_section(types[key])
        else value
        for key, value in data.items()
    }
    return cls(**values)


def check_keys(cls: type, data: Any, source: str, prefix: str = "") -> None:
    """Raise ValueError naming ``source`` and the dotted key for a key of ``data`` that section ``cls``
    (or a section nested in it) does not have; values are not checked."""
    if not isinstance(data, Mapping):
        raise ValueError(f"{source}: {prefix or 'the config'!r} must be a mapping of keys, got {data!r}")
    types = section_fields(cls)
    for key, value in data.items():
        dotted = f"{prefix}.{key}" if prefix else str(key)
        if key not in types:
            raise ValueError(f"{source}: unknown key {dotted!r}{suggest(key, types)}")
        if _is_section(types[key]):
            check_keys(types[key], value, source, dotted)


def check_dotted_key(cls: type, keys: Sequence[str]) -> str | None:
    """Why ``keys`` (a dotted path) names no settable value of section ``cls``, or None when it does."""
    node: Any = cls
    for depth, key in enumerate(keys):
        where = ".".join(keys[:depth]) or "the top level"
        if _is_free_form(node):
            return None
        types = section_fields(node)
        if key not in types:
            return f"unknown key {key!r} in {where}{suggest(key, types)}"
        node = types[key]
    if _is_section(node):
        return f"{'.'.join(keys)!r} is a section; set one of {sorted(section_fields(node))}"
    return None


def set_dotted(data: dict[str, Any], keys: Sequence[str], value: Any) -> None:
    """``data[k0][k1]... = value`` in a nested dict, creating the dicts on the way."""
    for key in keys[:-1]:
        child = data.get(key)
        if not isinstance(child, dict):
            child = data[key] = {}
        data = child
    data[keys[-1]] = value


def to_plain(value: Any) -> Any:
    """Sections to dicts, tuples to lists, paths to strings: JSON / YAML types only."""
    if isinstance(value, Section):
        return {f.name: to_plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): to_plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_plain(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


def merge(base: Mapping[str, Any], update: Mapping[str, Any]) -> dict[str, Any]:
    """``update`` over ``base``, mappings merged key by key, anything else replaced."""
    merged = dict(base)
    for key, value in update.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def normalise(section: Section, **values: Any) -> None:
    """Store checked values on a frozen section (from its ``__post_init__``)."""
    for name, value in values.items():
        object.__setattr__(section, name, value)


# ---------------------------------------------------------------- checks: each returns the value to store


def _fail(key: str, value: Any, expected: str) -> ValueError:
    return ValueError(f"{key}={value!r}: expected {expected}")


def check_bool(key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise _fail(key, value, "true or false")
    return value


def check_int(key: str, value: Any, minimum: int | None = None, *, optional: bool = False) -> int | None:
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or (minimum is not None and value < minimum):
        bound = "an integer" if minimum is None else f"an integer >= {minimum}"
        raise _fail(key, value, f"null or {bound}" if optional else bound)
    return value


def check_number(
    key: str,
    value: Any,
    low: float | None = None,
    high: float | None = None,
    *,
    open_low: bool = False,
    open_high: bool = False,
    optional: bool = False,
) -> float | None:
    """A finite real number in [low, high] (an open end where ``open_low`` / ``open_high``), as a float."""
    if value is None and optional:
        return None
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok and low is not None:
        ok = value > low if open_low else value >= low
    if ok and high is not None:
        ok = value < high if open_high else value <= high
    if not ok:
        left = "(" if open_low else "["
        right = ")" if open_high else "]"
        interval = f" in {left}{'-inf' if low is None else low}, {'inf' if high is None else high}{right}"
        what = "a finite number" + (interval if low is not None or high is not None else "")
        raise _fail(key, value, f"null or {what}" if optional else what)
    return float(value)


def check_choice(key: str, value: Any, choices: Sequence[Any]) -> Any:
    # type-exact: True must not pass for 1, nor 1 for True
    if not any(value == choice and type(value) is type(choice) for choice in choices):
        raise _fail(key, value, "one of " + ", ".join(map(repr, choices)))
    return value


def check_str(key: str, value: Any, *, optional: bool = False) -> str | None:
    if value is None and optional:
        return None
    if isinstance(value, Path):
        value = str(value)
    if not isinstance(value, str) or not value:
        raise _fail(key, value, "null or a non-empty string" if optional else "a non-empty string")
    return value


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


def check_strs(
    key: str, value: Any, *, what: str | None = None, allow_empty: bool = False
) -> tuple[str, ...]:
    if isinstance(value, str):
        value = [value]
    ok = isinstance(value, (list, tuple)) and (bool(value) or allow_empty)
    if not ok or not all(isinstance(v, str) and v for v in value):
        raise _fail(key, value, what or ("a list of names" if allow_empty else "a non-empty list of names"))
    return tuple(value)
