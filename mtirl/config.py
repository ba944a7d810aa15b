"""Frozen config dataclasses: documented fields, `--set key=value` overrides, and JSON round trips.

Every config in mtirl is a frozen dataclass whose fields are declared with :func:`param`, which
stores a one-line doc (and optional bounds) in the field's metadata. Nested config dataclasses
are addressed with dotted keys (``generator.max_kl=0.02``).
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import types
import typing
from collections.abc import Iterable, Mapping
from typing import Any, TypeVar

from mtirl.errors import ConfigError

C = TypeVar("C")

_MISSING = dataclasses.MISSING


def param(
    default: Any = _MISSING,
    doc: str = "",
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    choices: Iterable[Any] | None = None,
    factory: Any = _MISSING,
) -> Any:
    """A dataclass field with a one-line doc and optional bounds, checked by :func:`validate`."""
    meta = {"doc": doc, "ge": ge, "gt": gt, "le": le, "lt": lt,
            "choices": tuple(choices) if choices is not None else None}
    if factory is not _MISSING:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def validate(config: Any, prefix: str = "") -> None:
    """Raise :class:`ConfigError` for the first field outside its declared bounds."""
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        key = prefix + f.name
        if dataclasses.is_dataclass(value):
            validate(value, key + ".")
            continue
        m = f.metadata
        if m.get("choices") is not None and value not in m["choices"]:
            raise ConfigError(f"{key}={value!r} is not one of {', '.join(map(repr, m['choices']))}")
        if isinstance(value, bool) or not isinstance(value, int | float):
            continue
        checks = (("ge", lambda v, b: v >= b, ">="), ("gt", lambda v, b: v > b, ">"),
                  ("le", lambda v, b: v <= b, "<="), ("lt", lambda v, b: v < b, "<"))
        for name, ok, sym in checks:
            bound = m.get(name)
            if bound is not None and not ok(value, bound):
                raise ConfigError(f"{key}={value!r} is out of range: it must be {sym} {bound}")


def _field_type(cls: type, name: str) -> Any:
    hints = typing.get_type_hints(cls)
    return hints[name]


def _coerce(text: str, tp: Any, key: str) -> Any:
    """Parse `text` as a value of type `tp` (bool, int, float, str, Literal, Optional, tuple)."""
    origin = typing.get_origin(tp)
    if origin is typing.Literal:
        options = typing.get_args(tp)
        for option in options:
            if str(option) == text:
                return option
        raise ConfigError(f"{key}={text!r} is not one of {', '.join(map(repr, options))}")
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if text.lower() in ("none", "null") and len(args) < len(typing.get_args(tp)):
            return None
        errors = []
        for arg in args:
            try:
                return _coerce(text, arg, key)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{key}: cannot parse {text!r}")
    if origin is tuple:
        (inner, *_rest) = typing.get_args(tp) or (str,)
        parts = [p for p in text.strip("()[] ").split(",") if p.strip()]
        return tuple(_coerce(p.strip(), inner, key) for p in parts)
    if tp is bool:
        low = text.lower()
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise ConfigError(f"{key}={text!r} is not a boolean (use true or false)")
    if tp is int:
        try:
            return int(text)
        except ValueError:
            raise ConfigError(f"{key}={text!r} is not an integer") from None
    if tp is float:
        try:
            return float(text)
        except ValueError:
            raise ConfigError(f"{key}={text!r} is not a number") from None
    if tp is str:
        return text
    raise ConfigError(f"{key}: fields of type {tp!r} cannot be set from the command line")


def field_names(cls: type, prefix: str = "") -> list[str]:
    """All settable dotted keys of a config class."""
    out: list[str] = []
    for f in dataclasses.fields(cls):
        tp = _field_type(cls, f.name)
        if dataclasses.is_dataclass(tp):
            out += field_names(tp, prefix + f.name + ".")
        else:
            out.append(prefix + f.name)
    return out


def apply_overrides(config: C, overrides: Mapping[str, str], *, what: str = "config",
                    prefix: str = "") -> C:
    """Return a copy of `config` with dotted `key=value` overrides applied and bounds checked.

    `prefix` is how the user wrote the keys' group (``run.``), used in messages."""
    nested: dict[str, dict[str, str]] = {}
    direct: dict[str, Any] = {}
    cls = type(config)
    names = {f.name for f in dataclasses.fields(cls)}
    for key, text in overrides.items():
        head, _, rest = key.partition(".")
        if head not in names:
            close = difflib.get_close_matches(key, field_names(cls), n=3)
            hint = f"; did you mean {', '.join(prefix + c for c in close)}?" if close else ""
            raise ConfigError(f"unknown {what} key {prefix + key!r}{hint} (see `mtirl describe`)")
        tp = _field_type(cls, head)
        if rest:
            if not dataclasses.is_dataclass(tp):
                raise ConfigError(f"{what} key {head!r} has no sub-keys (got {key!r})")
            nested.setdefault(head, {})[rest] = text
        elif dataclasses.is_dataclass(tp):
            raise ConfigError(f"{what} key {key!r} is a group; set one of its fields, e.g. "
                              f"{key}.{field_names(tp)[0]}=...")
        else:
            direct[head] = _coerce(text, tp, prefix + key)
    for head, sub in nested.items():
        direct[head] = apply_overrides(getattr(config, head), sub, what=what,
                                       prefix=f"{prefix}{head}.")
    result = dataclasses.replace(config, **direct)
    validate(result, prefix)
    return result


def to_dict(config: Any) -> dict[str, Any]:
    """A JSON-ready dict of a (nested) config dataclass."""
    return json.loads(json.dumps(dataclasses.asdict(config)))


def from_dict(cls: type[C], data: Mapping[str, Any]) -> C:
    """Rebuild a config from :func:`to_dict` output; unknown keys are an error."""
    kwargs: dict[str, Any] = {}
    names = {f.name for f in dataclasses.fields(cls)}
    for key, value in data.items():
        if key not in names:
            raise ConfigError(f"unknown key {key!r} for {cls.__name__}")
        tp = _field_type(cls, key)
        if dataclasses.is_dataclass(tp):
            kwargs[key] = from_dict(tp, value)
        elif typing.get_origin(tp) is tuple and isinstance(value, list):
            kwargs[key] = tuple(value)
        else:
            kwargs[key] = value
    result = cls(**kwargs)
    validate(result)
    return result


def describe_rows(cls: type, prefix: str = "") -> list[tuple[str, str, str, str]]:
    """(key, type, default, doc) for every field, nested groups flattened with dotted keys."""
    rows = []
    defaults = cls()
    for f in dataclasses.fields(cls):
        tp = _field_type(cls, f.name)
        if dataclasses.is_dataclass(tp):
            rows += describe_rows(tp, prefix + f.name + ".")
            continue
        tname = getattr(tp, "__name__", None) or str(tp).replace("typing.", "")
        rows.append((prefix + f.name, tname, repr(getattr(defaults, f.name)), f.metadata.get("doc", "")))
    return rows


def parse_set_options(items: Iterable[str]) -> dict[str, str]:
    """Parse repeated ``key=value`` strings; a missing ``=`` is an error."""
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set expects key=value, got {item!r}")
        out[key.strip()] = value.strip()
    return out
