import importlib.metadata as md
import subprocess
import sys

import pytest

from mtirl import registry
from mtirl.errors import DuplicateNameError, PluginLoadError, UnknownNameError


@pytest.fixture
def fake_plugins(monkeypatch, tmp_path):
    """Entry points for the real built-ins plus extra ones the test adds."""
    (tmp_path / "broken_plugin_mod.py").write_text("raise ImportError('missing dependency zzz')\n")
    (tmp_path / "notanalgo_mod.py").write_text("class Thing:\n    pass\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    real = registry._entry_points
    extra: dict[str, list[md.EntryPoint]] = {"mtirl.algorithms": [], "mtirl.suites": [],
                                             "mtirl.sinks": []}
    monkeypatch.setattr(registry, "_entry_points", lambda group: real(group) + extra[group])
    yield extra
    sys.modules.pop("broken_plugin_mod", None)


def test_builtins_are_listed_without_importing_them():
    sys.modules.pop("mtirl_plugins.sgail", None)
    names = registry.entries("algorithm")
    assert "sgail" in names and "grid2" in registry.entries("suite")
    assert "mtirl_plugins.sgail" not in sys.modules
    assert registry.load_algorithm("sgail").__name__ == "SGAIL"
    assert "mtirl_plugins.sgail" in sys.modules


def test_unknown_name_lists_close_matches_and_all_names():
    with pytest.raises(UnknownNameError) as info:
        registry.load_algorithm("sgial")
    msg = str(info.value)
    assert "Did you mean sgail" in msg and "Available: " in msg and "sgail" in msg.split("Available:")[1]


def test_broken_plugin_is_reported_and_does_not_break_the_others(fake_plugins):
    fake_plugins["mtirl.algorithms"].append(
        md.EntryPoint("broken", "broken_plugin_mod:Algo", "mtirl.algorithms"))
    with pytest.raises(PluginLoadError, match="missing dependency zzz"):
        registry.load_algorithm("broken")
    statuses = {s.entry.name: s for s in registry.status_all()}
    assert not statuses["broken"].ok and "missing dependency zzz" in statuses["broken"].error
    assert statuses["sgail"].ok and statuses["grid2"].ok
    assert registry.load_algorithm("sgail").__name__ == "SGAIL"


def test_object_of_the_wrong_kind_is_refused(fake_plugins):
    fake_plugins["mtirl.algorithms"].append(
        md.EntryPoint("thing", "notanalgo_mod:Thing", "mtirl.algorithms"))
    with pytest.raises(PluginLoadError, match="not a subclass of mtirl.api.Algorithm"):
        registry.load_algorithm("thing")


def test_duplicate_names_are_an_error(fake_plugins):
    fake_plugins["mtirl.algorithms"].append(
        md.EntryPoint("sgail", "someone_else.sgail:SGAIL", "mtirl.algorithms"))
    with pytest.raises(DuplicateNameError, match="registered twice"):
        registry.entries("algorithm")


def test_describe_all_reads_docstrings_without_importing(fake_plugins):
    fake_plugins["mtirl.algorithms"].append(
        md.EntryPoint("broken", "broken_plugin_mod:Algo", "mtirl.algorithms"))
    fake_plugins["mtirl.algorithms"].append(
        md.EntryPoint("ghost", "no_such_module_zzz:Algo", "mtirl.algorithms"))
    for name in ("mtirl_plugins.sgail", "broken_plugin_mod"):
        sys.modules.pop(name, None)
    rows = {s.entry.name: s for s in registry.describe_all()}
    assert rows["sgail"].ok and rows["sgail"].doc.startswith("S-GAIL")
    assert rows["grid2"].doc.startswith("The S-GAIL paper's two-goal")
    # a module that exists is listed (its import error is --check's business), a missing one is not
    assert rows["broken"].ok and rows["broken"].doc == ""
    assert not rows["ghost"].ok and "no_such_module_zzz not found" in rows["ghost"].error
    assert "mtirl_plugins.sgail" not in sys.modules and "broken_plugin_mod" not in sys.modules


def test_list_parses_only_each_plugins_own_lines():
    source = ('"""Module."""\nimport torch\n\n\nclass Algo(\n    Base,\n):\n    """First line.\n\n'
              '    More."""\n\n    # a comment\n    x = 1\n\n@decorator\ndef after():\n    pass\n')
    tree = registry._definition_lines(source, "Algo")
    assert [type(n).__name__ for n in tree.body] == ["ClassDef"]  # not the import, not after()
    assert registry._first_line(registry.ast.get_docstring(tree.body[0])) == "First line."
    # every built-in's docstring comes from its own lines, not from parsing its whole module
    for kind in registry.GROUPS:
        for entry in registry.entries(kind).values():
            module_name, _, attr = entry.value.partition(":")
            spec = registry.importlib.util.find_spec(module_name)
            name = attr.split(".")[-1]
            node = registry._definition(registry._definition_lines(
                registry._source(spec.origin), name), name)
            assert node is not None, entry


def test_describe_reads_the_builtins_configs_without_torch_and_agrees_with_loading_them():
    """`mtirl describe` of every built-in imports only its settings module (no torch, no numpy,
    no simulator), and what it reads is what importing the plugin gives."""
    code = (
        "import sys\n"
        "from mtirl import registry\n"
        "found = {(k, n): registry.describe(k, n) for k in ('algorithm', 'suite')"
        " for n, e in registry.entries(k).items() if e.distribution == 'mtirl'}\n"
        "heavy = sorted(m for m in ('torch', 'numpy', 'mujoco', 'gymnasium', 'metaworld')"
        " if m in sys.modules)\n"
        "assert not heavy, heavy\n"
        "assert not any(d.imported for d in found.values())\n"
        "for (k, n), d in found.items():\n"
        "    cls = registry.load(k, n)\n"
        "    assert cls.Config is d.config, n\n"
        "    assert cls.__doc__.strip().splitlines()[0] == d.doc, n\n"
        "    if k == 'suite':\n"
        "        assert (dict(cls.run_defaults), dict(cls.algo_defaults)) =="
        " (d.run_defaults, d.algo_defaults), n\n"
        "print(len(found))\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    # (the built-ins only: an installed third-party plugin, such as the example package's grid4,
    # may define its config beside its environment and be imported)
    builtins = sum(e.distribution == "mtirl" for k in ("algorithm", "suite")
                   for e in registry.entries(k).values())
    assert int(result.stdout) == builtins >= 15  # 8 algorithms, 7 suites


def test_describe_imports_a_plugin_whose_source_does_not_settle_its_config(fake_plugins, tmp_path):
    (tmp_path / "light_cfg_mod.py").write_text(
        "from dataclasses import dataclass\n"
        "from mtirl.config import param\n\n"
        "@dataclass(frozen=True)\n"
        "class LightConfig:\n"
        "    width: int = param(3, 'a width')\n")
    (tmp_path / "describe_mod.py").write_text(
        "from dataclasses import dataclass\n"
        "from mtirl.api import Suite\n"
        "from mtirl.config import param\n"
        "from light_cfg_mod import LightConfig\n\n"
        "@dataclass(frozen=True)\n"
        "class HereConfig:\n"
        "    depth: int = param(2, 'a depth')\n\n"
        "class Base(Suite):\n"
        "    '''A base.'''\n"
        "    Config = LightConfig\n"
        "    run_defaults = {'success_bar': 0.9}\n\n"
        "class Static(Base):\n"
        "    '''Read from the source.'''\n"
        "    algo_defaults = {'disc_lr': '1e-4'}\n\n"
        "class Inline(Suite):\n"
        "    '''Its config is defined here.'''\n"
        "    Config = HereConfig\n\n"
        "class Computed(Base):\n"
        "    '''Its defaults are computed.'''\n"
        "    run_defaults = dict(success_bar=0.8)\n")
    for attr in ("Static", "Inline", "Computed"):
        fake_plugins["mtirl.suites"].append(
            md.EntryPoint(f"d-{attr.lower()}", f"describe_mod:{attr}", "mtirl.suites"))
    sys.modules.pop("describe_mod", None)
    static = registry.describe("suite", "d-static")
    assert not static.imported and "describe_mod" not in sys.modules
    assert static.config.__name__ == "LightConfig" and static.doc == "Read from the source."
    assert (static.run_defaults, static.algo_defaults) == ({"success_bar": 0.9}, {"disc_lr": "1e-4"})
    inline = registry.describe("suite", "d-inline")
    assert inline.imported and inline.config.__name__ == "HereConfig"
    computed = registry.describe("suite", "d-computed")
    assert computed.imported and computed.run_defaults == {"success_bar": 0.8}
    sys.modules.pop("describe_mod", None)
    sys.modules.pop("light_cfg_mod", None)
    with pytest.raises(UnknownNameError, match="Did you mean d-static"):
        registry.describe("suite", "d-statik")
