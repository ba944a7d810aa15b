"""Frozen config dataclasses: documented fields, `--set key=value` overrides, and JSON round trips.

Every config in mtirl is a frozen dataclass whose fields are declared with :func:`param`, which
stores a one-line doc (and optional bounds) in the field's metadata. Nested config dataclasses
are addressed with dotted keys (``generator.max_kl=0.02``).
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import json
import math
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
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{key}={value!r} is not a finite number")
        checks = (("ge", lambda v, b: v >= b, ">="), ("gt", lambda v, b: v > b, ">"),
                  ("le", lambda v, b: v <= b, "<="), ("lt", lambda v, b: v < b, "<"))
        for name, ok, sym in checks:
            bound = m.get(name)
            if bound is not None and not ok(value, bound):
                raise ConfigError(f"{key}={value!r} is out of range: it must be {sym} {bound}")


def _field_type(cls: type, name: str) -> Any:
    return _type_hints(cls)[name]


@functools.cache
def _type_hints(cls: type) -> dict[str, Any]:
    # resolved once per class: the annotations are strings (``from __future__ import
    # annotations``), and resolving them again for every field made listing S-GAIL's config
    # (``mtirl describe sgail``) take 8 ms instead of 1
    return typing.get_type_hints(cls)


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


def _check_key(cls: type, key: str, what: str, prefix: str) -> None:
    """Refuse a key whose first part is not a field of `cls`, with close-match suggestions."""
    head = key.partition(".")[0]
    if head not in {f.name for f in dataclasses.fields(cls)}:
        close = difflib.get_close_matches(key, field_names(cls), n=3)
        hint = f"; did you mean {', '.join(prefix + c for c in close)}?" if close else ""
        raise ConfigError(f"unknown {what} key {prefix + key!r}{hint} (see `mtirl describe`)")


def _has_default(f: dataclasses.Field) -> bool:
    return f.default is not _MISSING or f.default_factory is not _MISSING


def build_config(cls: type[C], overrides: Mapping[str, str], *, what: str = "config",
                 prefix: str = "") -> C:
    """Construct `cls` from dotted `key=value` overrides and check its bounds.

    Unlike ``apply_overrides(cls(), ...)`` this works for a config with fields that have no
    default: their values come from `overrides` (a nested config group without a default is
    built the same way from its dotted keys). A required field missing from `overrides` is a
    :class:`ConfigError` that says which ``--set`` to pass."""
    for key in overrides:  # a misspelt key explains a "missing" field better than the miss does
        _check_key(cls, key, what, prefix)
    required: dict[str, Any] = {}
    rest = dict(overrides)
    for f in dataclasses.fields(cls):
        if _has_default(f) or not f.init:
            continue
        tp = _field_type(cls, f.name)
        if dataclasses.is_dataclass(tp):
            sub = {k[len(f.name) + 1:]: rest.pop(k) for k in list(rest)
                   if k.startswith(f.name + ".")}
            required[f.name] = build_config(tp, sub, what=what, prefix=f"{prefix}{f.name}.")
        elif f.name in rest:
            required[f.name] = _coerce(rest.pop(f.name), tp, prefix + f.name)
        else:
            raise ConfigError(f"{what} needs a value for {prefix + f.name!r} (no default): "
                              f"pass --set {prefix}{f.name}=...")
    return apply_overrides(cls(**required), rest, what=what, prefix=prefix)


def apply_overrides(config: C, overrides: Mapping[str, str], *, what: str = "config",
                    prefix: str = "") -> C:
    """Return a copy of `config` with dotted `key=value` overrides applied and bounds checked.

    `prefix` is how the user wrote the keys' group (``run.``), used in messages."""
    nested: dict[str, dict[str, str]] = {}
    direct: dict[str, Any] = {}
    cls = type(config)
    for key, text in overrides.items():
        _check_key(cls, key, what, prefix)
        head, _, rest = key.partition(".")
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


REQUIRED = "(required)"
"""What :func:`describe_rows` shows as the default of a field that has none."""


def describe_rows(cls: type, prefix: str = "") -> list[tuple[str, str, str, str]]:
    """(key, type, default, doc) for every field, nested groups flattened with dotted keys.

    Defaults are read from the field declarations, never by calling ``cls()``, so a config with
    required fields (shown as ``(required)``) can still be described."""
    return _describe(cls, None, prefix)


def _describe(cls: type, defaults: Any, prefix: str) -> list[tuple[str, str, str, str]]:
    rows = []
    for f in dataclasses.fields(cls):
        tp = _field_type(cls, f.name)
        if defaults is not None:
            value: Any = getattr(defaults, f.name)
        elif f.default is not _MISSING:
            value = f.default
        elif f.default_factory is not _MISSING:
            value = f.default_factory()
        else:
            value = _MISSING
        if dataclasses.is_dataclass(tp):
            # a group's own default (a factory with chosen values) beats its class's defaults
            rows += _describe(tp, None if value is _MISSING else value, prefix + f.name + ".")
            continue
        tname = getattr(tp, "__name__", None) or str(tp).replace("typing.", "")
        shown = REQUIRED if value is _MISSING else repr(value)
        rows.append((prefix + f.name, tname, shown, f.metadata.get("doc", "")))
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
