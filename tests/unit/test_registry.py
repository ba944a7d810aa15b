import importlib.metadata as md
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
