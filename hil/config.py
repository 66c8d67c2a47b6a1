"""Typed, validated configuration from TOML tables.

Profiles and scenarios are frozen dataclasses. Each field may declare its limits in
``dataclasses.field(metadata=...)`` through :func:`spec`; :func:`from_table` then builds the
dataclass from a TOML table and refuses unknown keys, wrong types and out-of-range values with a
:class:`~hil.errors.ConfigError` that names the file, the dotted field and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from hil.errors import ConfigError
from hil.files import read_text

T = TypeVar("T")


def spec(
    default: Any = dataclasses.MISSING,
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    choices: tuple[str, ...] | None = None,
    doc: str = "",
    default_factory: Any = dataclasses.MISSING,
) -> Any:
    """A dataclass field with declared limits, checked by :func:`from_table`."""
    metadata = {"ge": ge, "gt": gt, "le": le, "lt": lt, "choices": choices, "doc": doc}
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def describe_limits(field: dataclasses.Field) -> str:
    """Human-readable limits of a field, e.g. ``a number > 0 and <= 100``."""
    meta = field.metadata
    if meta.get("choices"):
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    parts = [
        f"{op} {meta[key]:g}"
        for key, op in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<="))
        if meta.get(key) is not None
    ]
    return "a number" + (" " + " and ".join(parts) if parts else "")


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if origin in (tuple, list):
        args = typing.get_args(tp)
        inner = _type_name(args[0]) if args else "value"
        return f"a list of {inner}"
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


def _coerce(value: Any, tp: Any, where: str, source: str | None) -> Any:
    """Check ``value`` against the annotation ``tp`` and convert it (lists become tuples)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, where, source)
            except ConfigError:
                continue
        raise ConfigError(f"expected {_type_name(tp)}, got {value!r}", source=source, field=where)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(
                f"expected {_type_name(tp)}, got {value!r}", source=source, field=where
            )
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(
                _coerce(v, args[0], f"{where}[{i}]", source) for i, v in enumerate(value)
            )
        if len(value) != len(args):
            raise ConfigError(
                f"expected a list of {len(args)} values, got {len(value)}",
                source=source,
                field=where,
            )
        return tuple(_coerce(v, a, f"{where}[{i}]", source) for i, (v, a) in enumerate(
            zip(value, args, strict=True)))
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(f"expected a table, got {value!r}", source=source, field=where)
        return from_table(tp, value, source=source, prefix=where)
    if tp is float:
        # TOML integers are fine where a float is asked for; booleans are not numbers here.
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"expected a number, got {value!r}", source=source, field=where)
        if not math.isfinite(value):
            raise ConfigError(f"expected a finite number, got {value!r}", source=source,
                              field=where)
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"expected an integer, got {value!r}", source=source, field=where)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"expected true or false, got {value!r}", source=source, field=where)
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"expected a string, got {value!r}", source=source, field=where)
        return value
    raise TypeError(f"unsupported config type {tp!r} at {where}")


def _check_limits(value: Any, field: dataclasses.Field, where: str, source: str | None) -> None:
    meta = field.metadata
    if meta.get("choices") and value not in meta["choices"]:
        raise ConfigError(
            f"got {value!r}, expected {describe_limits(field)}", source=source, field=where
        )
    if not isinstance(value, int | float) or isinstance(value, bool):
        return
    bad = (
        (meta.get("gt") is not None and not value > meta["gt"])
        or (meta.get("ge") is not None and not value >= meta["ge"])
        or (meta.get("lt") is not None and not value < meta["lt"])
        or (meta.get("le") is not None and not value <= meta["le"])
    )
    if bad:
        raise ConfigError(
            f"got {value!r}, expected {describe_limits(field)}", source=source, field=where
        )


def from_table(
    cls: type[T], table: Mapping[str, Any], *, source: str | None = None, prefix: str = ""
) -> T:
    """Build the dataclass ``cls`` from a TOML table, validating every key.

    Raises:
        ConfigError: naming ``source`` and the dotted field, for an unknown key, a missing
            required key, a wrong type or a value outside the declared limits. A dataclass may
            define ``validate(self) -> None`` for checks across fields; it is called last.
    """
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    unknown = sorted(set(table) - set(fields))
    if unknown:
        where = f"{prefix}.{unknown[0]}" if prefix else unknown[0]
        raise ConfigError(
            f"unknown key; allowed here: {', '.join(sorted(fields))}", source=source, field=where
        )
    kwargs: dict[str, Any] = {}
    for name, field in fields.items():
        where = f"{prefix}.{name}" if prefix else name
        if name not in table:
            if (
                field.default is dataclasses.MISSING
                and field.default_factory is dataclasses.MISSING
            ):
                raise ConfigError(
                    f"missing; expected {_type_name(hints[name])}", source=source, field=where
                )
            continue
        value = _coerce(table[name], hints[name], where, source)
        _check_limits(value, field, where, source)
        kwargs[name] = value
    instance = cls(**kwargs)
    validate = getattr(instance, "validate", None)
    if validate is not None:
        try:
            validate()
        except ConfigError as error:
            inner = error.field or ""
            where = f"{prefix}.{inner}" if prefix and inner else (prefix or inner or None)
            raise ConfigError(error.message, source=source, field=where) from None
    return instance


def load_toml(path: str | Path, what: str = "a TOML file") -> dict[str, Any]:
    """Read a TOML file through :func:`hil.files.read_text` (a regular, capped, UTF-8 file),
    turning syntax errors into :class:`ConfigError`."""
    path = Path(path)
    text = read_text(path, what)
    if not text.strip():
        raise ConfigError(f"is empty; expected {what} (write at least one key; every key left "
                          "out keeps its default)", source=str(path))
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"not valid TOML: {error}", source=str(path)) from None
    except RecursionError:
        raise ConfigError("not valid TOML: nested too deeply", source=str(path)) from None
