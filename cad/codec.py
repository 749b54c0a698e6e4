"""One JSON codec for the frozen dataclasses of `cad.model`, driven by their fields and type hints.

A dataclass is encoded as a JSON object with one key per field, in field order. The type hint of each
field says how its value is written and read back:

- `float`, `int`, `bool`, `str` and `Literal[...]`: JSON scalars (numpy scalars become Python ones;
  a `Literal` is checked against its values when read);
- `np.ndarray`: nested lists (`ndarray.tolist()`); the dataclass's `__post_init__` fixes dtype and shape;
- `tuple[X, ...]`: a JSON array of X; `X | None`: X or null; a dataclass: a nested object.

Field metadata (`dataclasses.field(metadata=...)`) adjusts the document where the contract wants it:

- `FLATTEN`: the nested dataclass's keys sit in the parent object (PartFeatures' mass properties);
- `OMIT_NONE`: the key is left out when the value is None (and may be absent when read);
- a class attribute `__json_computed__` names read-only properties written after the fields and
  ignored when read (Symmetry's `order`).

Reading fills a missing key from the field's default, ignores keys it does not know (documents may be
extended), and raises `CodecError` naming the path of the first value that does not fit.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any, Literal, TypeVar, Union, get_args, get_origin

import numpy as np

T = TypeVar("T")

#: field metadata: merge the nested dataclass's keys into the parent object
FLATTEN = "json_flatten"
#: field metadata: leave the key out when the value is None
OMIT_NONE = "json_omit_none"


class CodecError(ValueError):
    """A document that does not fit the type it is read as; the message names the path."""


_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    hints = _HINTS.get(cls)
    if hints is None:
        hints = _HINTS[cls] = typing.get_type_hints(cls)
    return hints


def _fields(cls: type) -> tuple[dataclasses.Field[Any], ...]:
    return dataclasses.fields(cls)


def encode(obj: Any, omit: frozenset[str] = frozenset()) -> dict[str, Any]:
    """The JSON object (plain dicts, lists and scalars) of a dataclass instance; keys in `omit` are
    left out at the top level."""
    out: dict[str, Any] = {}
    _encode_into(obj, out, omit)
    return out


def _encode_into(obj: Any, out: dict[str, Any], omit: frozenset[str]) -> None:
    cls = type(obj)
    hints = _hints(cls)
    for f in _fields(cls):
        if f.name in omit:
            continue
        value = getattr(obj, f.name)
        if f.metadata.get(FLATTEN):
            _encode_into(value, out, frozenset())
            continue
        if value is None and f.metadata.get(OMIT_NONE):
            continue
        out[f.name] = _encode_value(value, hints[f.name])
    for name in getattr(cls, "__json_computed__", ()):
        out[name] = getattr(obj, name)


def _encode_value(value: Any, hint: Any) -> Any:
    if value is None:
        return None
    origin = get_origin(hint)
    if origin in (Union, types.UnionType):
        inner = [a for a in get_args(hint) if a is not type(None)]
        return _encode_value(value, inner[0]) if len(inner) == 1 else value
    if origin is tuple:
        args = get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return [_encode_value(v, args[0]) for v in value]
        return [_encode_value(v, a) for v, a in zip(value, args, strict=True)]
    if hint is np.ndarray:
        return np.asarray(value).tolist()
    if dataclasses.is_dataclass(hint):
        return encode(value)
    if origin is Literal or hint is str:
        return str(value)
    if hint is bool:
        return bool(value)
    if hint is int:
        return int(value)
    if hint is float:
        return float(value)
    raise TypeError(f"the codec cannot write a value of type {hint!r}")


def decode(cls: type[T], doc: Any, path: str = "") -> T:
    """An instance of the dataclass `cls` from its JSON object `doc` (see the module docstring)."""
    if not isinstance(doc, Mapping):
        raise CodecError(f"{path or 'the document'} must be a JSON object, not {_kind(doc)}")
    hints = _hints(cls)
    kwargs: dict[str, Any] = {}
    for f in _fields(cls):
        where = f"{path}.{f.name}" if path else f.name
        hint = hints[f.name]
        if f.metadata.get(FLATTEN):
            kwargs[f.name] = decode(hint, doc, path)
        elif f.name in doc:
            kwargs[f.name] = _decode_value(doc[f.name], hint, where)
        elif f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING:
            continue
        else:
            raise CodecError(f"{where} is missing")
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise CodecError(f"{path or 'the document'} is not a valid {cls.__name__}: {exc}") from exc


def _decode_value(value: Any, hint: Any, path: str) -> Any:
    origin = get_origin(hint)
    if origin in (Union, types.UnionType):
        args = get_args(hint)
        if value is None:
            if type(None) in args:
                return None
            raise CodecError(f"{path} must not be null")
        inner = [a for a in args if a is not type(None)]
        if len(inner) != 1:
            raise TypeError(f"the codec cannot read a union {hint!r}")
        return _decode_value(value, inner[0], path)
    if value is None:
        raise CodecError(f"{path} must not be null")
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise CodecError(f"{path} must be an array, not {_kind(value)}")
        args = get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_decode_value(v, args[0], f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise CodecError(f"{path} must have {len(args)} items, not {len(value)}")
        return tuple(_decode_value(v, a, f"{path}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))
    if origin is Literal:
        if value not in get_args(hint):
            allowed = ", ".join(repr(a) for a in get_args(hint))
            raise CodecError(f"{path} must be one of {allowed}, not {value!r}")
        return value
    if hint is np.ndarray:
        return _array(value, path)
    if dataclasses.is_dataclass(hint):
        return decode(typing.cast(type, hint), value, path)
    reader = _SCALARS.get(hint)
    if reader is None:
        raise TypeError(f"the codec cannot read a value of type {hint!r}")
    return reader(value, path)


def _array(value: Any, path: str) -> np.ndarray:
    if not isinstance(value, list | tuple):
        raise CodecError(f"{path} must be an array of numbers, not {_kind(value)}")
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise CodecError(f"{path} must be a regular array of numbers") from exc
    return a


def _number(value: Any, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CodecError(f"{path} must be a number, not {_kind(value)}")
    return float(value)


def _integer(value: Any, path: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise CodecError(f"{path} must be an integer, not {_kind(value)}")
    return value


def _boolean(value: Any, path: str) -> bool:
    if not isinstance(value, bool):
        raise CodecError(f"{path} must be true or false, not {_kind(value)}")
    return value


def _string(value: Any, path: str) -> str:
    if not isinstance(value, str):
        raise CodecError(f"{path} must be a string, not {_kind(value)}")
    return value


_SCALARS: dict[Any, Callable[[Any, str], Any]] = {float: _number, int: _integer, bool: _boolean, str: _string}


def _kind(value: Any) -> str:
    return {dict: "an object", list: "an array", str: "a string", bool: "a boolean", type(None): "null"}.get(
        type(value), type(value).__name__
    )
