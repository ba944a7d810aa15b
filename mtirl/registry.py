"""Entry-point discovery: names are listed without importing, loaded on demand, and strict.

Algorithms register in the group ``mtirl.algorithms``, suites in ``mtirl.suites`` and output
sinks in ``mtirl.sinks``, in the ``pyproject.toml`` of whatever distribution provides them; the
built-ins do exactly the same. ``mtirl list`` reads each plugin's docstring from its source
(:func:`describe_all`), ``mtirl describe`` its config, importing only the module the config comes
from where the source settles it (:func:`describe`).
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
import functools
import importlib
import importlib.metadata as md
import importlib.util
import re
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
    return _load_entry(table[name])


def _declared_api(module_name: str) -> str | None:
    """The module's ``MTIRL_API = "X.Y"``, read from its source without importing it (a plugin
    built for another API may fail on import), or None if it declares none."""
    import importlib.util

    try:
        spec = importlib.util.find_spec(module_name)
    except (ImportError, ValueError):
        return None
    tree = _module_tree(spec.origin) if spec is not None and spec.origin else None
    for node in tree.body if tree is not None else []:
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == "MTIRL_API" for t in node.targets) \
                and isinstance(node.value, ast.Constant):
            return str(node.value.value)
    return None


def _check_api(entry: Entry, declared: str | None) -> None:
    from mtirl import API_VERSION, api_compatible

    if declared is not None and not api_compatible(declared):
        raise PluginLoadError(
            f"{entry.kind} {entry.name!r} ({entry.value}, from {entry.distribution}) is built for "
            f"mtirl plugin API {declared}; this mtirl has {API_VERSION} (while the major is 0 "
            "each minor version breaks plugins): install a release of the plugin built for "
            f"{API_VERSION}")


def _load_entry(entry: Entry) -> Any:
    """:func:`load` of an entry already looked up."""
    kind, name = entry.kind, entry.name
    module_name = entry.value.partition(":")[0]
    _check_api(entry, _declared_api(module_name))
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
            out.append(Status(entry, True, _first_line(cls.__doc__)))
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


@dataclass(frozen=True)
class Described:
    """What ``mtirl describe`` shows of one algorithm or suite."""

    config: type
    """The plugin's ``Config`` dataclass."""
    doc: str
    """First line of the plugin class's docstring."""
    run_defaults: dict[str, Any]
    algo_defaults: dict[str, Any]
    imported: bool
    """Whether the plugin's own module was imported (False: read from its source)."""


def describe(kind: str, name: str) -> Described:
    """The config, docstring and defaults of the algorithm or suite `name`.

    Read from the plugin module's source, without importing it, when its class names its config
    ``Config = SomeConfig`` with ``SomeConfig`` imported from another module (the built-ins'
    ``settings`` modules, which import no torch) and writes ``run_defaults`` and
    ``algo_defaults`` as literals, if at all; only that config's module is imported. Anything
    else (a config defined beside the networks, defaults computed in code) imports the plugin,
    as :func:`load` does. Whether the plugin itself imports is ``mtirl list --check``'s question.
    """
    table = entries(kind)
    if name not in table:
        raise _unknown(kind, name, list(table))
    found = _static_described(table[name])
    if found is not None:
        return found
    cls = _load_entry(table[name])
    return Described(cls.Config, _first_line(cls.__doc__), dict(getattr(cls, "run_defaults", {})),
                     dict(getattr(cls, "algo_defaults", {})), imported=True)


_API_BASES = {("mtirl.api", "Suite"), ("mtirl.api", "Algorithm")}
"""Bases whose ``run_defaults`` and ``algo_defaults`` are known to be empty and that define no
``Config``."""


_TORCH_FREE_CONFIG = ("AdversarialConfig", "GeneratorConfig")
"""Configs :mod:`mtirl.plugin` re-exports from the torch-free :mod:`mtirl.plugin_config`."""


def _static_described(entry: Entry) -> Described | None:
    """:func:`describe` from the module's source, or None where the source does not settle it."""
    module_name, _, attr = entry.value.partition(":")
    if "." in attr:
        return None
    module = _module_names(module_name)
    if module is None or attr not in module.classes:
        return None
    wanted = ("Config", "run_defaults", "algo_defaults") if entry.kind == "suite" else ("Config",)
    values = _class_attributes(module.classes[attr], module, wanted)
    if values is None or "Config" not in values:
        return None
    config_node, where = values["Config"]
    if not isinstance(config_node, ast.Name) or config_node.id not in where.imported \
            or where.bound.get(config_node.id, 0) != 1:
        return None  # defined here (beside the networks), or bound more than once
    source, original = where.imported[config_node.id]
    if source == "mtirl.plugin" and original in _TORCH_FREE_CONFIG:
        source = "mtirl.plugin_config"  # the same class, without mtirl.plugin's torch
    try:
        config = getattr(importlib.import_module(source), original)
        defaults = {key: ast.literal_eval(values[key][0]) if key in values else {}
                    for key in ("run_defaults", "algo_defaults")}
    except Exception:  # anything unexpected: import the plugin instead
        return None
    if not (isinstance(config, type) and dataclasses.is_dataclass(config)) \
            or not all(isinstance(v, dict) for v in defaults.values()):
        return None
    return Described(config, _first_line(ast.get_docstring(module.classes[attr])),
                     defaults["run_defaults"], defaults["algo_defaults"], imported=False)


@dataclass(frozen=True)
class _ModuleNames:
    """What :func:`_top_level_names` read from one module's source."""

    name: str
    classes: dict[str, ast.ClassDef]
    imported: dict[str, tuple[str, str]]
    bound: dict[str, int]


def _module_names(module_name: str) -> _ModuleNames | None:
    """The top-level names of module `module_name`, read from its source without importing it
    (only its parent packages are imported, as :func:`importlib.util.find_spec` does); None
    where it has no readable ``.py`` source."""
    try:
        spec = importlib.util.find_spec(module_name)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        return None
    tree = _module_tree(spec.origin)
    if tree is None:
        return None
    package = module_name if spec.submodule_search_locations is not None else \
        module_name.rpartition(".")[0]
    return _ModuleNames(module_name, *_top_level_names(tree, package))


def _top_level_names(tree: ast.Module, package: str) -> tuple[
        dict[str, ast.ClassDef], dict[str, tuple[str, str]], dict[str, int]]:
    """The module's top-level classes, its ``from X import Y [as Z]`` names (Z -> (X, Y)) and
    how many times each top-level name is bound."""
    classes: dict[str, ast.ClassDef] = {}
    imported: dict[str, tuple[str, str]] = {}
    bound: dict[str, int] = {}

    def bind(name: str) -> None:
        bound[name] = bound.get(name, 0) + 1

    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            classes[node.name] = node
            bind(node.name)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            bind(node.name)
        elif isinstance(node, ast.ImportFrom):
            try:
                source = importlib.util.resolve_name("." * node.level + (node.module or ""),
                                                     package) if node.level else node.module
            except (ImportError, ValueError):
                continue
            for alias in node.names:
                if source and alias.name != "*":
                    imported[alias.asname or alias.name] = (source, alias.name)
                bind(alias.asname or alias.name)
        elif isinstance(node, ast.Import):
            for alias in node.names:
                bind(alias.asname or alias.name.partition(".")[0])
        elif isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for target in targets:
                for sub in ast.walk(target):
                    if isinstance(sub, ast.Name):
                        bind(sub.id)
        else:  # if, try, with, for ... at module level may bind anything
            for sub in ast.walk(node):
                if isinstance(sub, ast.Name) and isinstance(sub.ctx, ast.Store):
                    bind(sub.id)
                elif isinstance(sub, (ast.ClassDef, ast.FunctionDef, ast.alias)):
                    bind(getattr(sub, "asname", None) or sub.name)
    return classes, imported, bound


def _class_attributes(node: ast.ClassDef, module: _ModuleNames, wanted: tuple[str, ...]
                      ) -> dict[str, tuple[ast.expr, _ModuleNames]] | None:
    """The value expressions of the `wanted` class attributes as the class resolves them, each
    with the module whose names it is written in: the class's own body first, then its one base
    class (of the same module, or imported from another module whose source is read the same
    way), and so on; None where a base that could supply one of them cannot be read
    (``mtirl.api``'s Suite and Algorithm supply none, so a chain ending there leaves the rest at
    their empty defaults)."""
    values: dict[str, tuple[ast.expr, _ModuleNames]] = {}
    seen: set[tuple[str, str]] = set()
    while True:
        if (module.name, node.name) in seen or node.decorator_list:
            return None  # a cycle, or a decorator that may change the class
        seen.add((module.name, node.name))
        own: dict[str, tuple[ast.expr, _ModuleNames]] = {}
        for stmt in node.body:
            if isinstance(stmt, ast.Assign) and len(stmt.targets) == 1:
                target, value = stmt.targets[0], stmt.value
            elif isinstance(stmt, ast.AnnAssign) and stmt.value is not None:
                target, value = stmt.target, stmt.value
            else:
                continue
            if isinstance(target, ast.Name) and target.id in wanted:
                own[target.id] = (value, module)  # the last assignment in a body wins
        values = own | values  # a subclass's own value wins over its base's
        if all(w in values for w in wanted):
            return values
        if not all(isinstance(b, ast.Name) for b in node.bases):
            return None
        bases = [b.id for b in node.bases if module.imported.get(b.id) not in _API_BASES]
        if not bases:
            return values
        if len(bases) > 1:
            return None  # the method resolution order would have to be worked out
        if bases[0] in module.classes:
            node = module.classes[bases[0]]
            continue
        if bases[0] not in module.imported or module.bound.get(bases[0], 0) != 1:
            return None
        source, original = module.imported[bases[0]]
        base_module = _module_names(source)
        if base_module is None or original not in base_module.classes:
            return None  # a re-export, a compiled module: import the plugin instead
        module, node = base_module, base_module.classes[original]


@functools.cache
def _module_tree(path: str) -> ast.Module | None:
    """The parsed source of one module file (several plugins often share a file)."""
    try:
        return ast.parse(_source(path))
    except (OSError, SyntaxError, UnicodeDecodeError):
        return None


def _static_doc(path: str | None, name: str) -> str:
    """First docstring line of class (or function) `name` defined at the top of the module at
    `path`; empty when it cannot be read that way (an alias, a compiled module). Only the
    definition's own lines are parsed (``mtirl list`` reads every plugin; whole modules take
    several times longer), the whole module where they do not parse alone."""
    if not path or not path.endswith(".py"):
        return ""
    try:
        source = _source(path)
    except (OSError, UnicodeDecodeError):
        return ""
    node = _definition(_definition_lines(source, name), name) or \
        _definition(_module_tree(path), name)
    return _first_line(ast.get_docstring(node)) if node is not None else ""


def _definition_lines(source: str, name: str) -> ast.Module | None:
    """The parsed lines of the top-level ``class``/``def`` `name` alone: from its first line to
    the next line that starts a new top-level statement; None where that does not parse."""
    match = re.search(rf"^(?:class|def|async def)\s+{re.escape(name)}\b", source, re.MULTILINE)
    if match is None:
        return None
    rest = source[match.start():]
    body = rest.find("\n") + 1  # the search starts on the line after the definition's first
    end = re.search(r"^(?![\s)#]|$)", rest[body:], re.MULTILINE) if body else None
    try:
        return ast.parse(rest if end is None else rest[:body + end.start()])
    except SyntaxError:
        return None


def _definition(tree: ast.Module | None, name: str) -> ast.ClassDef | ast.FunctionDef | \
        ast.AsyncFunctionDef | None:
    for node in tree.body if tree is not None else ():
        if isinstance(node, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) \
                and node.name == name:
            return node
    return None


def _first_line(doc: str | None) -> str:
    """A docstring's first sentence (which may run over several lines; its first paragraph if
    no sentence ends there): the one-line description `mtirl list` shows."""
    paragraph = []
    for line in (doc or "").strip().splitlines():
        if not line.strip():
            break
        paragraph.append(line.strip())
    text, depth = " ".join(paragraph), 0
    for i, ch in enumerate(text):
        depth += (ch in "([{") - (ch in ")]}")
        if ch == "." and depth <= 0 and (i + 1 == len(text) or text[i + 1] == " "):
            return text[:i + 1]
    return text


@functools.cache
def _source(path: str) -> str:
    with open(path, encoding="utf-8") as f:
        return f.read()
