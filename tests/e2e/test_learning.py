import numpy as np

from mtirl.runner import execute, resolve


def test_short_sgail_run_learns(tmp_path):
    """40 iterations: success from every start rises well above where it began."""
    spec = resolve("sgail", "grid2", 0, {"run.eval_every": "39"}, iterations=40)
    execute(spec, tmp_path)
    from mtirl.record import read_metrics

    rows = read_metrics(tmp_path / "grid2" / "sgail" / "seed0" / "metrics.jsonl")
    evals = [r for r in rows if "eval/bottom_left/success_all_starts" in r]
    first, last = evals[0], evals[-1]

    def mean(r):
        return np.mean([r["eval/bottom_left/success_all_starts"], r["eval/top_right/success_all_starts"]])

    loss_keys = [k for k in rows[-1] if k.startswith(("disc/", "gen/"))]
    assert all(np.isfinite(r[k]) for r in rows for k in loss_keys)
    assert mean(first) < 0.15
    assert mean(last) > 0.9, f"success from every start only reached {mean(last):.3f}"
