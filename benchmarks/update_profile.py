"""Where one S-GAIL update's time goes, against its FLOP floor: the phases, the matrix products
by shape, and the products the floor assumes at full speed that run far below it.

    python benchmarks/update_profile.py [--suites reacher2,grid2] [--repeats 5] [--out results/bench]

For each suite: S-GAIL with the run defaults, one thread, two iterations of collect + update to
leave the start, then the same update (the third iteration's batch, from the same saved state)
`repeats` times. Reported:

- the update's wall time (median, min-max) and the phases inside it, timed by wrapping the
  discriminator's steps, the pseudo-rewards, the value regression, the TRPO step and its
  conjugate gradient;
- the FLOPs torch's profiler counts for ``aten::mm`` and ``aten::addmm`` in one update, beside
  the floor's count (``benchmarks/limits.py``'s ``flops_of``, on the same batch) and the float32
  matmul rate of a [4096, 128] x [128, 128] product;
- every product shape with its calls, time and GFLOP/s, slowest first;
- for the weight gradients of thin layers (a layer with few inputs or outputs, whose product
  autograd takes as ``grad^T @ x`` to match the weight's layout), the same product taken as
  ``(x^T @ grad)^T``: its time and whether the result is equal bit for bit.

Writes ``update_profile.{json,md}``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any

import torch
from common import SavedUpdate, machine, spread
from limits import flops_of, matmul_gflops

import mtirl.generator.learner as learner_module
import mtirl.generator.trpo as trpo_module


def _timed(owner: Any, name: str, acc: dict[str, float], label: str) -> None:
    """Wrap owner.name so that its wall time adds to acc[label]."""
    fn = getattr(owner, name)

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            acc[label] = acc.get(label, 0.0) + time.perf_counter() - start

    setattr(owner, name, wrapper)


def profile_suite(case: str, repeats: int) -> dict[str, Any]:
    torch.set_num_threads(1)
    saved_update = SavedUpdate(case)
    spec, demos, algo, batch = (saved_update.spec, saved_update.demos, saved_update.algo,
                                saved_update.batch)
    fresh = saved_update.restore

    acc: dict[str, float] = {}
    saved = (learner_module.trpo_step, trpo_module.conjugate_gradient)
    _timed(algo, "discriminator_step", acc, "discriminator steps")
    _timed(algo, "generator_rewards", acc, "pseudo-rewards and discriminator metrics")
    _timed(algo.learner, "_update_value", acc, "value regression")
    _timed(learner_module, "trpo_step", acc, "TRPO step")
    _timed(trpo_module, "conjugate_gradient", acc, "of which conjugate gradient")
    times = []
    try:
        for _ in range(repeats):
            fresh()
            start = time.perf_counter()
            algo.update(demos, batch)
            times.append(time.perf_counter() - start)
    finally:
        learner_module.trpo_step, trpo_module.conjugate_gradient = saved
        for owner, name in ((algo, "discriminator_step"), (algo, "generator_rewards"),
                            (algo.learner, "_update_value")):
            delattr(owner, name)  # the instance's wrapper; the class's method shows again
    phases = {k: 1000 * v / repeats for k, v in acc.items()}

    fresh()
    with torch.profiler.profile(with_flops=True, record_shapes=True) as prof:
        algo.update(demos, batch)
    shapes = []
    for e in prof.key_averages(group_by_input_shape=True):
        if e.key not in ("aten::mm", "aten::addmm"):
            continue
        ms = e.self_cpu_time_total / 1000
        shapes.append({"op": e.key, "shapes": [list(s) for s in e.input_shapes if s],
                       "calls": e.count, "ms": ms, "gflop": e.flops / 1e9,
                       "gflops_per_s": e.flops / 1e9 / (ms / 1000) if ms else 0.0})
    shapes.sort(key=lambda r: -r["ms"])
    return {"update_ms": spread([1000 * t for t in times]), "phases_ms": phases,
            "profiled_gflop": sum(r["gflop"] for r in shapes),
            "profiled_matmul_ms": sum(r["ms"] for r in shapes),
            "floor_gflop": sum(flops_of(algo, batch, demos, spec.algo_config).values()) / 1e9,
            "env_steps": batch.env_steps, "shapes": shapes,
            "thin_weight_grads": thin_layouts(shapes)}


def thin_layouts(shapes: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The weight-gradient products grad^T @ x of [out, B] x [B, in] with in or out below 16,
    timed against (x^T @ grad)^T on random data of the same shapes."""
    out = []
    for r in shapes:
        if r["op"] != "aten::mm" or len(r["shapes"]) != 2:
            continue
        (m, k), (k2, n) = r["shapes"]
        if k != k2 or k < 512 or min(m, n) >= 16 or max(m, n) < 16:
            continue
        grad, x = torch.randn(k, m), torch.randn(k, n)
        as_autograd = _ms(lambda g=grad, x=x: g.t().mm(x))
        swapped = _ms(lambda g=grad, x=x: x.t().mm(g).t())
        out.append({"shapes": r["shapes"], "calls": r["calls"], "as_autograd_ms": as_autograd,
                    "swapped_ms": swapped,
                    "bit_equal": bool(torch.equal(grad.t().mm(x), x.t().mm(grad).t()))})
    return out


def _ms(fn, n: int = 30) -> float:
    for _ in range(3):
        fn()
    times = []
    for _ in range(n):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1000 * statistics.median(times)


def write_markdown(result: dict[str, Any], path: Path) -> None:
    mm = result["matmul_gflops_1_thread"]
    md = ["# One S-GAIL update: where its time goes against its FLOP floor", "",
          f"Command: `{result['command']}`. {result['machine']['cpus']} CPUs, one torch thread; "
          f"float32 matmul [4096, 128] x [128, 128]: {mm:.1f} GFLOP/s. The same update (the third "
          "iteration's batch, from one saved state) timed repeatedly; the products' times are "
          "torch's profiler's, which adds its own overhead.", ""]
    for name, r in result["suites"].items():
        u = r["update_ms"]
        floor_ms = 1000 * r["floor_gflop"] / mm
        md += [f"## {name}", "",
               f"- update: {u['median']:.0f} ms (min-max {u['min']:.0f}-{u['max']:.0f}, "
               f"{u['repeats']} repeats), {r['env_steps']:,} env steps in the batch; the floor "
               f"counts {r['floor_gflop']:.2f} GFLOP, {floor_ms:.0f} ms at the matmul rate "
               f"({u['median'] / floor_ms:.2f}x it)",
               f"- the profiler counts {r['profiled_gflop']:.2f} GFLOP in `mm` and `addmm`, which "
               f"take {r['profiled_matmul_ms']:.0f} ms "
               f"({r['profiled_gflop'] / (r['profiled_matmul_ms'] / 1000):.1f} GFLOP/s overall)",
               "- phases (ms per update): " + ", ".join(f"{k} {v:.0f}"
                                                       for k, v in r["phases_ms"].items()), "",
               "| product | shapes | calls | ms | GFLOP | GFLOP/s |", "|---|---|---:|---:|---:|---:|"]
        for s in r["shapes"][:20]:
            md.append(f"| {s['op']} | {' x '.join(str(x) for x in s['shapes'])} | {s['calls']} | "
                      f"{s['ms']:.1f} | {s['gflop']:.3f} | {s['gflops_per_s']:.1f} |")
        if r["thin_weight_grads"]:
            md += ["", "Thin layers' weight gradients, autograd's `grad^T @ x` against "
                   "`(x^T @ grad)^T` (random data, medians of 30):", "",
                   "| shapes | calls per update | as autograd (ms) | swapped (ms) | bit-equal |",
                   "|---|---:|---:|---:|---|"]
            for t in r["thin_weight_grads"]:
                md.append(f"| {' x '.join(str(x) for x in t['shapes'])} | {t['calls']} | "
                          f"{t['as_autograd_ms']:.2f} | {t['swapped_ms']:.2f} | "
                          f"{'yes' if t['bit_equal'] else 'no'} |")
        md.append("")
    path.write_text("\n".join(md))
    print("\n".join(md))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suites", default="reacher2,grid2")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", type=Path, default=Path("results/bench"))
    args = parser.parse_args()
    command = f"python benchmarks/update_profile.py --suites {args.suites} --repeats {args.repeats}"
    result: dict[str, Any] = {"machine": machine(), "command": command,
                              "matmul_gflops_1_thread": matmul_gflops(1, 5), "suites": {}}
    for case in args.suites.split(","):
        result["suites"][case] = profile_suite(case, args.repeats)
        print(case, f"{result['suites'][case]['update_ms']['median']:.0f} ms", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "update_profile.json").write_text(json.dumps(result, indent=2) + "\n")
    write_markdown(result, args.out / "update_profile.md")


if __name__ == "__main__":
    main()
