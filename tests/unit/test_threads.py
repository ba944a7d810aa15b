"""Thread settings: the update's torch threads, the cores a run may use, and the share the
matrix gives each of its side-by-side runs."""

from __future__ import annotations

from pathlib import Path

import torch

from mtirl import registry
from mtirl.api import CORES_ENV, available_cores
from mtirl.runner import execute, resolve


def test_available_cores_follows_the_cap(monkeypatch) -> None:
    monkeypatch.delenv(CORES_ENV, raising=False)
    every = available_cores()
    assert every >= 1
    monkeypatch.setenv(CORES_ENV, "1")
    assert available_cores() == 1
    monkeypatch.setenv(CORES_ENV, str(every + 5))  # a cap above the machine changes nothing
    assert available_cores() == every
    monkeypatch.setenv(CORES_ENV, "not a number")
    assert available_cores() == every


def test_update_runs_on_update_threads_and_the_rest_on_threads(tmp_path: Path, monkeypatch) -> None:
    seen: list[int] = []
    sgail = registry.load_algorithm("sgail")  # (the class the runner will build)
    update = sgail.update

    def spy(self, expert, generated):
        seen.append(torch.get_num_threads())
        return update(self, expert, generated)

    monkeypatch.setattr(sgail, "update", spy)
    before = torch.get_num_threads()
    try:
        for update_threads, want in (("2", 2), ("1", 1)):
            execute(resolve("sgail", "grid2", 0, {"run.iterations": "2",
                                                  "run.update_threads": update_threads,
                                                  "run.sinks": ""}),
                    tmp_path / update_threads)
            assert seen[-2:] == [want, want]
            assert torch.get_num_threads() == 1  # back to run.threads after each update
    finally:
        torch.set_num_threads(before)


def test_matrix_workers_get_a_share_of_the_cores(monkeypatch) -> None:
    from mtirl import matrix

    monkeypatch.delenv(CORES_ENV, raising=False)
    monkeypatch.setenv(CORES_ENV, "")  # restored by monkeypatch after the test
    matrix._share_cores("1")
    assert available_cores() == 1
