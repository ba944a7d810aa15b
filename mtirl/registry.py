"""Entry-point discovery: names are listed without importing, loaded on demand, and strict.

Algorithms register in the group ``mtirl.algorithms``, suites in ``mtirl.suites`` and output
sinks in ``mtirl.sinks``, in the ``pyproject.toml`` of whatever distribution provides them; the
built-ins do exactly the same.
"""

from __future__ import annotations

import ast
import difflib
import functools
import importlib.metadata as md
import importlib.util
import traceback
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from mtirl.errors import DuplicateNameError, PluginLoadError, UnknownNameError

if TYPE_CHECKING:
    from mtirl.api import Algorithm, Suite
    from mtirl.sinks import Sink

GROUPS = {"algorithm": "mtirl.algorithms", "suite": "mtirl.suites", "sink": "mtirl.sinks"}
_NEEDS_CONFIG = ("algorithm", "suite")


def _base(kind: str) -> type:
    """The class a plugin of `kind` must subclass (imported here, not at start-up: mtirl.api
    imports torch)."""
    if kind == "sink":
        from mtirl.sinks import Sink

        return Sink
    from mtirl.api import Algorithm, Suite

    return Algorithm if kind == "algorithm" else Suite


@dataclass(frozen=True)
class Entry:
    """One registered name, not yet imported."""

    kind: str
    name: str
    value: str
    """``module:attribute`` as written in the entry point."""
    distribution: str


def _entry_points(group: str) -> list[md.EntryPoint]:
    return list(md.entry_points(group=group))


def _dist_name(ep: md.EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    if dist is None:
        return "?"
    # (reading the name parses the distribution's METADATA file: once per distribution)
    key = str(getattr(dist, "_path", id(dist)))
    if key not in _DIST_NAMES:
        _DIST_NAMES[key] = dist.name
    return _DIST_NAMES[key]


_DIST_NAMES: dict[str, str] = {}


def entries(kind: str) -> dict[str, Entry]:
    """All names of one kind (``algorithm``, ``suite`` or ``sink``); two distributions claiming one name
    (with different targets) is a :class:`DuplicateNameError`."""
    found: dict[str, Entry] = {}
    for ep in _entry_points(GROUPS[kind]):
        entry = Entry(kind, ep.name, ep.value, _dist_name(ep))
        old = found.get(ep.name)
        if old is not None and old.value != entry.value:
            raise DuplicateNameError(
                f"{kind} name {ep.name!r} is registered twice: {old.value} (from {old.distribution})"
                f" and {entry.value} (from {entry.distribution}); uninstall one of them")
        found[ep.name] = entry
    return dict(sorted(found.items()))


def _unknown(kind: str, name: str, names: list[str]) -> UnknownNameError:
    close = difflib.get_close_matches(name, names, n=3, cutoff=0.5)
    hint = f" Did you mean {', '.join(close)}?" if close else ""
    return UnknownNameError(
        f"unknown {kind} {name!r}.{hint} Available: {', '.join(names) or '(none)'}")


def load(kind: str, name: str) -> Any:
    """Import and return the class registered as `name`, checking it is the right kind."""
    table = entries(kind)
    if name not in table:
        raise _unknown(kind, name, list(table))
    entry = table[name]
    try:
        obj = _import(entry.value)
    except Exception as exc:  # a plugin's import error is reported, never swallowed
        raise PluginLoadError(
            f"{kind} {name!r} ({entry.value}, from {entry.distribution}) failed to import: "
            f"{type(exc).__name__}: {exc}") from exc
    base = _base(kind)
    if not (isinstance(obj, type) and issubclass(obj, base)):
        raise PluginLoadError(f"{kind} {name!r} ({entry.value}) is not a subclass of "
                              f"mtirl.api.{base.__name__}")
    if kind in _NEEDS_CONFIG and not hasattr(obj, "Config"):
        raise PluginLoadError(f"{kind} {name!r} ({entry.value}) defines no Config dataclass")
    return obj


def _import(value: str) -> Any:
    module_name, _, attr = value.partition(":")
    module = __import__(module_name, fromlist=["_"])
    obj = module
    for part in attr.split(".") if attr else []:
        obj = getattr(obj, part)
    return obj


def load_algorithm(name: str) -> type[Algorithm]:
    return load("algorithm", name)


def load_suite(name: str) -> type[Suite]:
    return load("suite", name)


def load_sink(name: str) -> type[Sink]:
    return load("sink", name)


@dataclass(frozen=True)
class Status:
    entry: Entry
    ok: bool
    doc: str
    error: str = ""


def status_all() -> list[Status]:
    """Import every plugin and say which load; a broken one is listed with its error."""
    out = []
    for kind in GROUPS:
        for entry in entries(kind).values():
            try:
                cls = load(kind, entry.name)
            except PluginLoadError as exc:
                cause = exc.__cause__ or exc
                last = traceback.format_exception_only(type(cause), cause)[-1].strip()
                out.append(Status(entry, False, "", last))
                continue
            doc = (cls.__doc__ or "").strip().splitlines()
            out.append(Status(entry, True, doc[0] if doc else ""))
    return out


def describe_all() -> list[Status]:
    """Every plugin with the first line of its class docstring, read from the module's source
    without importing it (``mtirl list``); ``ok`` False, with the reason, when the module cannot
    be found. Whether a plugin imports is :func:`status_all`'s question."""
    out = []
    for kind in GROUPS:
        for entry in entries(kind).values():
            module_name, _, attr = entry.value.partition(":")
            try:
                spec = importlib.util.find_spec(module_name)
            except (ImportError, ValueError) as exc:  # a parent package fails to import
                out.append(Status(entry, False, "", f"{type(exc).__name__}: {exc}"))
                continue
            if spec is None:
                out.append(Status(entry, False, "", f"module {module_name} not found"))
                continue
            out.append(Status(entry, True, _static_doc(spec.origin, attr.split(".")[-1])))
    return out


@functools.cache
def _module_tree(path: str) -> ast.Module | None:
    """The parsed source of one module file (several plugins often share a file)."""
    try:
        with open(path, encoding="utf-8") as f:
            return ast.parse(f.read())
    except (OSError, SyntaxError, UnicodeDecodeError):
        return None


def _static_doc(path: str | None, name: str) -> str:
    """First docstring line of class (or function) `name` defined at the top of the module at
    `path`; empty when it cannot be read that way (an alias, a compiled module)."""
    tree = _module_tree(path) if path and path.endswith(".py") else None
    if tree is None:
        return ""
    for node in tree.body:
        if isinstance(node, (ast.ClassDef, ast.FunctionDef)) and node.name == name:
            doc = (ast.get_docstring(node) or "").strip().splitlines()
            return doc[0] if doc else ""
    return ""
