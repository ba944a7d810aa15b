"""A plugin package written from docs/PLUGINS.md alone: tests/plugin_pkg holds the page's
public-base recipe character for character, imports only the public API, is found through its
entry point as an installed distribution is, passes `mtirl check`, and trains row for row as
the built-in it mirrors. The registry refuses a plugin built for another plugin API in one line."""

import ast
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PKG = ROOT / "tests" / "plugin_pkg"
RUN = ["--suite", "grid2", "--iterations", "3", "--set", "run.envs_per_task=8", "--set",
       "run.eval_trials=4", "--set", "run.eval_all_starts=false", "--set", "run.sinks="]


def recipe() -> str:
    page = (ROOT / "docs" / "PLUGINS.md").read_text()
    found = re.search(r"```python\n(# my_pkg/shaped_airl.py\n.*?)```", page, re.S)
    assert found, "PLUGINS.md lost its shaped-discriminator recipe"
    return found.group(1)


def installed(tmp: Path, name: str, entry_points: str) -> Path:
    """A distribution's metadata as pip writes it (what importlib.metadata finds on sys.path)."""
    info = tmp / f"{name}-0.1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1.0\n")
    (info / "entry_points.txt").write_text(entry_points)
    return tmp


def mtirl(path: list[Path], *args: str) -> subprocess.CompletedProcess:
    env = {"PYTHONPATH": ":".join(map(str, path))}
    import os

    return subprocess.run([sys.executable, "-m", "mtirl.cli", *args], capture_output=True,
                          text=True, timeout=600, env=os.environ | env)


def test_the_package_is_the_page_and_imports_only_the_public_api():
    source = (PKG / "my_pkg" / "shaped_airl.py").read_text()
    assert source == recipe()
    imported = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            imported.add(node.module)
        elif isinstance(node, ast.Import):
            imported |= {a.name for a in node.names}
    assert {m for m in imported if m.startswith("mtirl")} == {"mtirl.plugin"}
    assert imported <= {"mtirl.plugin", "torch"}


@pytest.mark.slow
def test_the_package_passes_mtirl_check_and_trains_as_the_built_in(tmp_path):
    eps = "[mtirl.algorithms]\nshaped-airl = my_pkg.shaped_airl:ShapedAIRL\n"
    path = [PKG, installed(tmp_path / "site", "my_pkg", eps)]
    listed = mtirl(path, "list")
    assert "shaped-airl" in listed.stdout, listed.stdout + listed.stderr
    checked = mtirl(path, "check", "shaped-airl", "--suite", "grid2")
    assert checked.returncode == 0, checked.stdout + checked.stderr

    rows = {}
    for algo, extra in (("shaped-airl", []),
                        ("sgail", ["--set", "reward_form=shaped", "--set", "beta=0"])):
        done = mtirl(path, "run", "--algo", algo, *RUN, *extra, "--out", str(tmp_path / algo))
        assert done.returncode == 0, done.stderr
        lines = (tmp_path / algo / "grid2" / algo / "seed0" / "metrics.jsonl").read_text()
        rows[algo] = [json.loads(r) for r in lines.splitlines()]
    mine, built_in = rows["shaped-airl"], rows["sgail"]
    assert len(mine) == len(built_in) == 3
    for a, b in zip(mine, built_in):
        # S-GAIL also logs its beta schedule; every other number is the same
        assert {k for k in b if k not in a} <= {"beta"}, set(b) ^ set(a)
        assert {k: v for k, v in b.items() if k in a} == a


def test_a_plugin_built_for_another_api_is_refused_in_one_line(tmp_path):
    src = tmp_path / "src" / "old_pkg"
    src.mkdir(parents=True)
    (src / "__init__.py").write_text("")
    (src / "algo.py").write_text('MTIRL_API = "0.1"\nraise ImportError("never imported")\n')
    eps = "[mtirl.algorithms]\nold-airl = old_pkg.algo:Old\n"
    path = [tmp_path / "src", installed(tmp_path / "site", "old_pkg", eps)]
    for args in (["check", "old-airl"], ["run", "--algo", "old-airl", "--out", str(tmp_path / "r")]):
        done = mtirl(path, *args)
        assert done.returncode == 2, done.stdout + done.stderr
        lines = [ln for ln in (done.stdout + done.stderr).splitlines() if ln.strip()]
        hits = [ln for ln in lines if "built for mtirl plugin API 0.1" in ln]
        assert len(hits) == 1 and "this mtirl has 0.2" in hits[0], lines
        assert "Traceback" not in done.stderr and "never imported" not in done.stderr


def test_api_compatibility_rule():
    from mtirl.plugin import api_compatible

    assert api_compatible("0.2", "0.2")
    assert not api_compatible("0.1", "0.2") and not api_compatible("0.3", "0.2")
    assert api_compatible("1.0", "1.3") and not api_compatible("1.4", "1.3")
    assert not api_compatible("2.0", "1.9") and not api_compatible("x", "0.2")


def test_a_config_module_on_the_torch_free_api_imports_no_torch(tmp_path):
    (tmp_path / "cfg.py").write_text(
        "from dataclasses import dataclass\n"
        "from mtirl.plugin_config import AdversarialConfig, param\n\n"
        "@dataclass(frozen=True)\nclass C(AdversarialConfig):\n"
        "    w: float = param(1.0, 'a weight', ge=0.0)\n")
    done = subprocess.run([sys.executable, "-c", "import sys, cfg; print('torch' in sys.modules)"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "False", done.stderr


def test_describing_the_recipe_imports_no_torch(tmp_path):
    """Its Config is the public AdversarialConfig: describe reads it from the torch-free
    mtirl.plugin_config, without importing the plugin (2.8 s with torch, a fraction without)."""
    import os

    eps = "[mtirl.algorithms]\nshaped-airl = my_pkg.shaped_airl:ShapedAIRL\n"
    path = [PKG, installed(tmp_path / "site", "my_pkg", eps)]
    code = ("import sys; from mtirl import registry; d = registry.describe('algorithm', "
            "'shaped-airl'); print('torch' in sys.modules, d.imported, d.config.__name__)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          env=os.environ | {"PYTHONPATH": ":".join(map(str, path))})
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["False", "False", "AdversarialConfig"]
