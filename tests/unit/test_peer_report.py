"""benchmarks/peer.py's report survives its own cases: no AIRL among the peers, and a best peer
that held the bar in only some runs (counted at its budget time, and said so)."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
peer = pytest.importorskip("peer")

CASE = {"suite": "reacher2", "task": "red", "index": 0, "env_id": "mtirl/Reacher2Red-v0",
        "bar": 0.95, "budget": 327_680, "iterations": 80, "command": "c", "commit": "x"}


def peer_run(seed, held_at):
    return {"side": "imitation", "algo": "gail", "seed": seed, "best_success": 1.0,
            "held": {"env_steps": 1, "wall_time": held_at} if held_at else None,
            "first": None, "env_steps": 327_680, "wall_time": 300.0, "throughput": 1000.0}


def mtirl_run(seed, held_at):
    point = {"env_steps": 1, "wall_time": held_at, "train_wall": held_at - 1, "iteration": 40}
    return {"side": "mtirl", "algo": "sgail", "seed": seed, "first": point, "held": point,
            "first_all_tasks": point, "held_all_tasks": point, "best_success": 1.0,
            "env_steps": 1, "wall_time": 60.0, "throughput": 8000.0}


def test_a_report_without_airl_and_with_a_partly_held_best_peer():
    runs = [peer_run(10, 100.0), peer_run(11, 120.0), peer_run(12, None),
            *(mtirl_run(s, 30.0 + s) for s in range(5))]
    lines, extra = peer.section(CASE, runs)
    assert extra["ratio"] is None  # there is no AIRL peer to take it against
    best = [k for k in extra["ratios"] if "best peer" in k and "slowest" not in k
            and "evaluation excluded" not in k]
    assert len(best) == 1 and "1/3 runs at their budget time" in best[0]
    # the peer's median counts the unheld run at its 300 s budget: median(100, 120, 300) = 120
    assert extra["ratios"][best[0]] == pytest.approx(32.0 / 120.0)
    assert any("Ratios" in ln for ln in lines)


def test_a_report_of_peer_runs_only_writes(tmp_path):
    partial = peer.partial({"machine": {}, "cases": []}, CASE, "c", [peer_run(10, 100.0)])
    peer.write(partial, tmp_path)
    assert (tmp_path / "peer.json").exists() and (tmp_path / "peer.md").exists()
