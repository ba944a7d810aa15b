from mtirl.testing import check_algorithm, check_suite


def test_grid4_conforms():
    check_suite("grid4")


def test_gail_gp_conforms_on_grid4_and_grid2():
    check_algorithm("gail-gp", suite="grid4")
    check_algorithm("gail-gp", suite="grid2")


def test_grid4_task_is_a_gymnasium_env_from_a_fresh_interpreter():
    """The module prefix imports grid4, which registers its ids; the shortest path then reaches
    the top-right goal with -1 per step."""
    import json
    import subprocess
    import sys

    script = """
import json, gymnasium, numpy as np
env = gymnasium.make("mtirl_example.grid4:mtirl/Grid4TopRight-v0")
obs, info = env.reset(seed=0, options={"start_cells": np.array([[0, 0]])})
steps = []
for action in [0] * 8 + [1] * 8:  # +x along the bottom edge, then +y up the right edge
    obs, r, term, trunc, info = env.step(action)
    steps.append([r, term, trunc])
print(json.dumps({"shape": list(obs.shape), "dtype": str(obs.dtype), "cell": int(obs.argmax()),
                  "steps": steps, "success": bool(info["success"])}))
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.splitlines()[-1])
    assert out["shape"] == [81] and out["dtype"] == "float32"
    assert out["cell"] == 8 * 9 + 8 and out["success"]
    assert out["steps"] == [[0.0, False, False]] * 15 + [[1.0, True, False]]
