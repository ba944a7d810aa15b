import os

import pytest
import torch


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory, monkeypatch):
    """Demonstrations are cached in a per-session temporary folder, never in the user's home."""
    monkeypatch.setenv("MTIRL_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))
    torch.set_num_threads(1)


def pytest_configure(config):
    os.environ.setdefault("MTIRL_CACHE", "")
