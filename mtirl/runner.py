"""One run: set-up, then a short loop (collect, update, evaluators, sinks) -> summary.

A run's folder is ``<out>/<suite>/<algo>/seed<k>/`` and holds ``config.json`` (everything
resolved), ``metrics.jsonl`` (one row per iteration), ``summary.json`` and ``recording.rrd``.
:func:`execute` refuses bad input before touching the folder, takes the folder's lock (one
writer at a time), prepares or resumes the folder, and hands over to :class:`Training`, whose
:meth:`Training.learn` is the loop itself.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import signal
import time
import uuid
import warnings
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mtirl import registry
from mtirl.api import (
    Algorithm,
    AlgorithmContext,
    Suite,
    SuiteSpec,
    Trajectories,
    available_cores,
)
from mtirl.config import apply_overrides, build_config, field_names, to_dict
from mtirl.demos import get_demos, load_demos, validate_demos
from mtirl.errors import ConfigError, MtirlError, PluginLoadError, RunDirError, UnsupportedError
from mtirl.evaluation import EvalSetup, at_bar, close_all, evaluators
from mtirl.fileio import atomic_write, atomic_write_text
from mtirl.lock import RunLock
from mtirl.nets import layer_options
from mtirl.record import finish_rrd, has_end, repair_rrd
from mtirl.rollout import collect
from mtirl.settings import RunConfig
from mtirl.signals import StopFlag
from mtirl.sinks import FanOut, JsonLinesSink, Sink, SinkSetup
from mtirl.state import LoopState

MAX_SEED = 2**32 - 1
"""Run seeds are bounded so that every seed derived from them (x 1,000,003 at most) stays within
what ``torch.manual_seed`` and numpy accept."""


@dataclass(frozen=True)
class RunSpec:
    """Everything that identifies a run."""

    algo: str
    suite: str
    seed: int
    run: RunConfig
    algo_config: Any
    suite_config: Any
    label: str = ""
    """Folder name of the algorithm configuration (a matrix variant); defaults to `algo`."""

    @property
    def name(self) -> str:
        return self.label or self.algo

    def with_label(self, label: str) -> RunSpec:
        return dataclasses.replace(self, label=label)

    def resolved(self) -> dict[str, Any]:
        return {"algo": self.algo, "label": self.name, "suite": self.suite, "seed": self.seed,
                "run": to_dict(self.run), "algorithm": to_dict(self.algo_config),
                "suite_config": to_dict(self.suite_config)}


def algorithm_context(run_spec: RunSpec, suite: Suite) -> AlgorithmContext:
    """What the run's algorithm is built from: the suite's spec (with ``finite_states`` off when
    ``run.unique_rows`` is false), the seed, the iteration budget and the tabular MDP."""
    spec = suite.spec
    if spec.finite_states and not run_spec.run.unique_rows:
        spec = dataclasses.replace(spec, finite_states=False)
    return AlgorithmContext(spec, run_spec.seed, run_spec.run.iterations, tabular=suite.tabular())


def build_algorithm(algo_cls: Callable[..., Algorithm], run_spec: RunSpec, suite: Suite,
                    *args: Any) -> Algorithm:
    """``algo_cls(algorithm_context(run_spec, suite), run_spec.algo_config, *args)``, its
    networks built with the run's layer options (``run.thin_input_grad``)."""
    with layer_options(thin_input_grad=run_spec.run.thin_input_grad):
        return algo_cls(algorithm_context(run_spec, suite), run_spec.algo_config, *args)


def _split_overrides(overrides: Mapping[str, str]) -> dict[str, dict[str, str]]:
    """``run.*`` and ``suite.*`` keys to their groups (prefix removed), the rest to the algorithm."""
    groups: dict[str, dict[str, str]] = {"run": {}, "suite": {}, "algo": {}}
    for key, value in overrides.items():
        head, _, rest = key.partition(".")
        if head in ("run", "suite") and rest:
            groups[head][rest] = value
        else:
            groups["algo"][key] = value
    return groups


def resolve_suite(suite: str, run_overrides: Mapping[str, str],
                  suite_overrides: Mapping[str, str]) -> tuple[type[Suite], RunConfig, Any]:
    """The suite class, the run config (the suite's ``run_defaults``, then the overrides) and the
    suite config: the part of :func:`resolve` that needs no algorithm (``mtirl demos``)."""
    suite_cls = registry.load_suite(suite)
    try:
        run_base = dataclasses.replace(RunConfig(), **dict(suite_cls.run_defaults))
    except TypeError as exc:
        raise PluginLoadError(f"suite {suite!r} has bad run_defaults: {exc}") from None
    run_cfg = apply_overrides(run_base, run_overrides, what="run", prefix="run.")
    for name in run_cfg.sinks:
        registry.load_sink(name)  # unknown or broken sinks are refused now, not mid-run
    suite_cfg = build_config(suite_cls.Config, suite_overrides, what=f"suite {suite!r}",
                              prefix="suite.")
    return suite_cls, run_cfg, suite_cfg


def resolve(algo: str, suite: str, seed: int, overrides: Mapping[str, str],
            iterations: int | None = None) -> RunSpec:
    """Load the plugins and apply ``--set`` overrides: ``run.*`` and ``suite.*`` go to the run and
    suite configs, everything else to the algorithm's."""
    if not 0 <= seed <= MAX_SEED:
        raise ConfigError(f"seed must be in 0..{MAX_SEED}, got {seed}")
    algo_cls = registry.load_algorithm(algo)
    groups = _split_overrides(overrides)
    if iterations is not None:
        groups["run"]["iterations"] = str(iterations)
    suite_cls, run_cfg, suite_cfg = resolve_suite(suite, groups["run"], groups["suite"])
    settable = set(field_names(algo_cls.Config))
    # the suite's algorithm defaults apply where this algorithm has the key; --set wins
    declined = getattr(algo_cls, "declines_suite_defaults", frozenset())
    suggested = {k: str(v) for k, v in dict(suite_cls.algo_defaults).items()
                 if k in settable and k not in declined}
    algo_cfg = build_config(algo_cls.Config, suggested | groups["algo"], what=f"algorithm {algo!r}")
    return RunSpec(algo, suite, seed, run_cfg, algo_cfg, suite_cfg)


def run_dir(out: Path, run_spec: RunSpec) -> Path:
    return out / run_spec.suite / run_spec.name / f"seed{run_spec.seed}"


def stored_config(path: Path) -> dict[str, Any] | None:
    """The resolved config a run folder holds, or None (absent or unreadable)."""
    try:
        return json.loads((path / "config.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None


RUN_FILES = ("config.json", "metrics.jsonl", "timing.jsonl", "summary.json", "checkpoint.pt")
"""The files of a run folder (besides its recording*.rrd segments)."""


def run_files(path: Path) -> list[str]:
    """The names of the run files `path` holds (empty for a new or empty folder)."""
    found = [name for name in RUN_FILES if (path / name).exists()]
    return found + sorted(p.name for p in path.glob("recording*.rrd"))


def prepare_dir(path: Path, run_spec: RunSpec, *, force: bool) -> None:
    """Refuse to start over a run that is there already, unless `force`: any folder holding a
    run file, with or without its config.json."""
    if force:
        return
    if (path / "config.json").exists():
        if stored_config(path) != run_spec.resolved():
            raise RunDirError(f"{path} holds a run with a different config; name this one's "
                              "folder with --name, choose another --out, or pass --force to "
                              "replace it")
        raise RunDirError(f"{path} already holds this run; pass --force to run it again")
    found = run_files(path)
    if found:
        raise RunDirError(f"{path} holds run files ({', '.join(found)}) without a config.json; "
                          "choose another --out or pass --force to replace them")


# -- memory -----------------------------------------------------------------------------------

_FLOATS_PER_STEP_OVERHEAD = 1_600
"""Network activations and gradients per batch row of the default 128-wide discriminator, policy
and value networks, in float32 numbers (a generous round figure)."""


def estimate_memory(spec: SuiteSpec, run: RunConfig) -> int:
    """Bytes the largest batch of one iteration needs: the padded trajectories, their flat
    copies (s and s' and features) and the networks' activations over them, for the training
    rollouts and the evaluation episodes together. A lower bound: the environments' own state
    is not counted."""
    per_step = 4 * (4 * spec.obs_dim + 2 * spec.action_dim + _FLOATS_PER_STEP_OVERHEAD)
    episodes = (run.envs_per_task + 2 * run.eval_trials + max(run.demos, 0)) * spec.n_tasks
    return per_step * (spec.horizon + 1) * episodes


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux ``MemAvailable``), or None."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_memory(spec: SuiteSpec, run: RunConfig) -> None:
    """Refuse, with one line, a run whose batches cannot fit in this machine's memory."""
    need, have = estimate_memory(spec, run), available_memory()
    if have is not None and need > have:
        raise ConfigError(
            f"this run needs about {need / 2**30:.1f} GiB for one iteration's batches "
            f"(run.envs_per_task={run.envs_per_task}, run.eval_trials={run.eval_trials}, "
            f"{spec.n_tasks} tasks x {spec.horizon + 1} steps); {have / 2**30:.1f} GiB is "
            "available: lower run.envs_per_task or run.eval_trials")


# -- checkpoints ------------------------------------------------------------------------------

CHECKPOINT_FORMAT = 2


def save_checkpoint(path: Path, algo: Algorithm, state: LoopState,
                    generators: Mapping[str, torch.Generator]) -> None:
    """Write the algorithm's state and the loop's atomically (temporary file, then rename)."""
    payload = {"format": CHECKPOINT_FORMAT, "loop": state.to_dict(),
               "generators": {k: g.get_state() for k, g in generators.items()},
               "algorithm": algo.state_dict()}
    # a failed write (a full disk) leaves the previous checkpoint as it was, and no temporary
    atomic_write(path, lambda fh: torch.save(payload, fh))


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Read a checkpoint with ``weights_only=True``: nothing from disk is unpickled."""
    try:
        state = torch.load(path, weights_only=True)
    except Exception as exc:
        raise MtirlError(f"checkpoint {path} is unreadable ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise MtirlError(f"checkpoint {path} is not an mtirl checkpoint of format "
                         f"{CHECKPOINT_FORMAT} (an older mtirl wrote it?); start the run again "
                         "with --force")
    return state


# -- signals and checks -----------------------------------------------------------------------

class Interrupted(Exception):
    """SIGINT or SIGTERM stopped the run at an iteration boundary."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


ProgressFn = Callable[[int, dict[str, Any]], None]


def _check_metrics(metrics: Any, algo: str, iteration: int) -> None:
    """An algorithm's update must return {"group/name": number}; NaN or infinity stops the run."""
    if not isinstance(metrics, Mapping):
        raise PluginLoadError(f"algorithm {algo!r} returned {type(metrics).__name__} from update(), "
                              "expected a dict of metric name -> number")
    for key, value in metrics.items():
        if not isinstance(key, str) or isinstance(value, bool) or not isinstance(value, int | float):
            raise PluginLoadError(f"algorithm {algo!r} returned a malformed metric {key!r}: "
                                  f"{value!r} (expected a number)")
        if isinstance(value, float) and not math.isfinite(value):
            raise FloatingPointError(f"{key} became {value} at iteration {iteration}")


@contextlib.contextmanager
def _overflow_is_numerical(iteration: int) -> Iterator[None]:
    """torch's "value cannot be converted to type float without overflow" (a setting such as
    ``disc_lr=1e38``, finite as a Python float, that overflows float32 inside an update) is a
    numerical fault like a NaN metric: one line, not a traceback."""
    try:
        yield
    except RuntimeError as exc:
        if "overflow" not in str(exc):
            raise
        raise FloatingPointError(f"{exc} at iteration {iteration} (a setting too large for "
                                 "float32?)") from exc


def check_rows(path: Path, next_iteration: int) -> None:
    """Refuse to resume onto a JSON-lines file that lost rows: every iteration before
    `next_iteration` must be there, in order, each row whole. Only the last line may be torn
    (a kill while it was written); it is cut by :func:`_truncate_rows`."""
    if not path.exists():
        if next_iteration > 0:
            raise RunDirError(f"{path} is missing, so the rows of iterations 0-{next_iteration - 1} "
                              "are lost; --resume would leave them out (start again with --force)")
        return
    lines = path.read_text(encoding="utf-8").splitlines()
    seen = []
    for i, line in enumerate(lines):
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            if i == len(lines) - 1:
                break  # a torn last line
            raise RunDirError(f"{path} line {i + 1} is not a JSON row (a corrupt row in the "
                              "middle); --resume would lose the rows after it (repair the file "
                              "or start again with --force)") from None
        it = row.get("iteration") if isinstance(row, dict) else None
        if isinstance(it, int) and it < next_iteration:
            seen.append(it)
    if seen != list(range(next_iteration)):
        missing = sorted(set(range(next_iteration)) - set(seen))
        what = (f"lacks the rows of iterations {_ranges(missing)}" if missing
                else "holds rows out of order or twice")
        raise RunDirError(f"{path} {what}; --resume would leave them out (start again with "
                          "--force)")


def _ranges(values: list[int]) -> str:
    """``0-3, 7``: a short form of sorted integers."""
    parts, start = [], None
    for i, v in enumerate(values):
        if start is None:
            start = v
        if i == len(values) - 1 or values[i + 1] != v + 1:
            parts.append(str(start) if start == v else f"{start}-{v}")
            start = None
    return ", ".join(parts)


def _truncate_rows(path: Path, next_iteration: int) -> None:
    """Keep the JSON-lines rows of iterations before `next_iteration` (drops a torn last line;
    :func:`check_rows` has refused anything worse)."""
    if not path.exists():
        return
    keep = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            break
        if row.get("iteration", -1) < next_iteration:
            keep.append(line)
    atomic_write_text(path, "".join(k + "\n" for k in keep))


# -- one run ----------------------------------------------------------------------------------

def _demonstrations(run: RunConfig, suite: Suite) -> tuple[Trajectories, Path]:
    from mtirl.minari_io import dataset_id, load_minari

    name = dataset_id(run.demo_file)
    if run.demo_tasks and name is None:
        raise ConfigError("run.demo_tasks applies to Minari datasets only "
                          "(run.demo_file=minari:<dataset id>)")
    if name is not None:
        demos = load_minari(name, suite, run.terminal, run.demo_tasks)
        validate_demos(demos, suite, Path(run.demo_file))
        return demos, Path(run.demo_file)
    if run.demo_file:
        demo_file = Path(run.demo_file)
        demos, _ = load_demos(demo_file)
        validate_demos(demos, suite, demo_file)
        return demos, demo_file
    return get_demos(suite, run.demos, run.demo_seed, run.terminal)


def open_folder(path: Path, run_spec: RunSpec, *, force: bool, resume: bool = False) -> dict[str, Any] | None:
    """Make the folder ready to write (the lock is held): the checkpoint to resume from, or
    None for a fresh run (the folder then holds only its config.json)."""
    if resume and (path / "config.json").exists():
        if stored_config(path) != run_spec.resolved():
            raise RunDirError(f"{path} holds a run with a different config; --resume continues "
                              "only the same run")
        if (path / "checkpoint.pt").exists():
            checkpoint = load_checkpoint(path / "checkpoint.pt")
            check_rows(path / "metrics.jsonl", int(checkpoint["loop"]["iteration"]))
            return checkpoint
        # no checkpoint yet (killed before the first): the run starts again from iteration 0,
        # which writes the same rows again
    else:
        prepare_dir(path, run_spec, force=force)
    for name in ("metrics.jsonl", "timing.jsonl", "summary.json", "checkpoint.pt"):
        (path / name).unlink(missing_ok=True)
    for seg in path.glob("recording*.rrd"):
        seg.unlink()
    path.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path / "config.json", json.dumps(run_spec.resolved(), indent=2) + "\n")
    return None


def execute(run_spec: RunSpec, out: Path, *, force: bool = False, resume: bool = False,
            progress: ProgressFn | None = None) -> dict[str, Any]:
    """Run `run_spec` to completion, writing its folder under `out`; returns the summary.

    With `resume`, a run folder holding the same config continues from its last checkpoint and
    ends with the same metrics, row for row, as the run left alone would have. SIGINT and
    SIGTERM stop the run at the end of the current iteration with a checkpoint written, the
    recording closed and the summary marked interrupted; :class:`Interrupted` is then raised.
    A folder another process is writing is refused (:class:`mtirl.lock.RunLockedError`).
    """
    path = run_dir(out, run_spec)
    # Everything that can refuse bad input does so before the run folder is touched.
    suite = registry.load_suite(run_spec.suite)(run_spec.suite_config)
    algo_cls = registry.load_algorithm(run_spec.algo)
    if algo_cls.requires_tabular and suite.tabular() is None:
        raise ConfigError(f"{run_spec.algo} needs a suite with a tabular MDP (Suite.tabular); "
                          f"{run_spec.suite} has none")
    if suite.spec.has_descriptors and not algo_cls.takes_descriptors:
        raise UnsupportedError(
            f"{run_spec.algo} cannot run on {run_spec.suite}: its tasks are described by "
            "descriptors (new tasks among them), and this method keeps one model per task or "
            "latent codes instead of taking the task as given")
    check_memory(suite.spec, run_spec.run)
    demos, demo_file = _demonstrations(run_spec.run, suite)
    with RunLock(path):
        checkpoint = open_folder(path, run_spec, force=force, resume=resume)
        if checkpoint is not None and checkpoint["loop"]["iteration"] >= run_spec.run.iterations:
            return json.loads((path / "summary.json").read_text())
        training = Training(run_spec, suite, demos, demo_file, path, checkpoint)
        return training.run(progress)


class Training:
    """One run's objects - algorithm, environments, evaluators, sinks - and its loop."""

    def __init__(self, run_spec: RunSpec, suite: Suite, demos: Trajectories, demo_file: Path,
                 path: Path, checkpoint: dict[str, Any] | None,
                 algo: Algorithm | None = None) -> None:
        """`algo` replaces the registered algorithm `run_spec.algo` names (``mtirl retrain``
        trains a prebuilt one)."""
        self.run_spec, self.run_cfg, self.suite = run_spec, run_spec.run, suite
        self.demos, self.demo_file, self.path = demos, demo_file, path
        run, seed = self.run_cfg, run_spec.seed
        torch.set_num_threads(run.threads)
        self.update_threads = run.update_threads or available_cores()
        if algo is None:
            algo = build_algorithm(registry.load_algorithm(run_spec.algo), run_spec, suite)
        self.algo: Algorithm = algo
        self.collect_gen = torch.Generator().manual_seed(seed)
        self.eval_gen = torch.Generator().manual_seed(seed + 1)  # sampled evaluation actions
        self.state = LoopState(recording_id=str(uuid.uuid4()))
        if checkpoint is not None:
            self.algo.load_state_dict(checkpoint["algorithm"])
            self.state = LoopState.from_dict(checkpoint["loop"])
            self.collect_gen.set_state(checkpoint["generators"]["collect"])
            self.eval_gen.set_state(checkpoint["generators"]["eval"])
            self.state.segments += 1
            for name in ("metrics.jsonl", "timing.jsonl"):
                _truncate_rows(path / name, self.state.iteration)
            for seg in sorted(path.glob("recording*.rrd")):
                repair_rrd(seg)
                if not finish_rrd(seg) and not has_end(seg):
                    warnings.warn(f"{seg} has no end (its run was killed) and could not be "
                                  "rewritten: the viewer reads it, `rerun rrd verify` reports "
                                  "it", stacklevel=2)
        self.env = suite.make_env(run.envs_per_task, seed)
        self.task = torch.as_tensor(np.asarray(self.env.task_ids), dtype=torch.int64)
        self.evaluators = evaluators(EvalSetup(suite, run, seed, self.eval_gen, self.clock),
                                     self.algo)
        self.sink = self._sinks(resumed=checkpoint is not None)
        self._start = time.perf_counter() - self.state.wall_offset

    def clock(self) -> float:
        """Training seconds so far, earlier segments of a resumed run included."""
        return time.perf_counter() - self._start

    def _sinks(self, *, resumed: bool) -> Sink:
        run_spec, suite = self.run_spec, self.suite
        setup = SinkSetup(
            run_dir=self.path, spec=suite.spec, scene=suite.scene(),
            has_values=self.algo.has_value and suite.value_map() is not None,
            has_frames=suite.can_render,
            run_name=f"{run_spec.name} on {run_spec.suite}, seed {run_spec.seed}",
            config=run_spec.resolved(), resumed=resumed, segment=self.state.segments,
            recording_id=self.state.recording_id, units=dict(suite.metric_units))
        sinks: list[Sink] = [JsonLinesSink(setup)]
        for name in dict.fromkeys(self.run_cfg.sinks):  # in order, each once
            if name != "jsonl":  # always on, first
                sinks.append(registry.load_sink(name)(setup))
        return FanOut(sinks)

    def collect(self, it: int) -> Trajectories | None:
        """This iteration's generator rollouts (None for methods that need none)."""
        if not self.algo.uses_rollouts:
            return None
        # Starts are drawn from a seed of this iteration's own, so a resumed run draws the same.
        batch = collect(self.env, self.algo.policy(), self.algo.context(self.task),
                        horizon=self.suite.spec.horizon, terminal=self.run_cfg.terminal,
                        deterministic=False, generator=self.collect_gen,
                        seed=(self.run_spec.seed + 7) * 7_919 + it)
        self.state.env_steps += batch.env_steps
        return batch

    def learn(self, progress: ProgressFn | None = None) -> None:
        """The loop: collect, update, evaluators, write - until the last iteration or a signal."""
        run, state, algo = self.run_cfg, self.state, self.algo
        with StopFlag() as stop:
            for it in range(state.iteration, run.iterations):
                state.iteration = it
                t0 = time.perf_counter()
                warm: dict[str, float] = {}
                if it == 0:  # a fresh run (a resumed one starts from its checkpoint's iteration)
                    torch.set_num_threads(self.update_threads)
                    with _overflow_is_numerical(it):
                        warm = algo.warm_start(self.demos)
                    torch.set_num_threads(run.threads)
                    _check_metrics(warm, self.run_spec.algo, it)
                tw = time.perf_counter()
                batch = self.collect(it)
                t1 = time.perf_counter()
                torch.set_num_threads(self.update_threads)
                with _overflow_is_numerical(it):
                    train = algo.update(self.demos, batch)
                torch.set_num_threads(run.threads)
                t2 = time.perf_counter()
                _check_metrics(train, self.run_spec.algo, it)
                train = warm | train
                row: dict[str, Any] = {"iteration": it, "env_steps": state.env_steps} | train
                row |= self._train_success(batch)
                for evaluator in self.evaluators:
                    out = evaluator.on_iteration(state, algo, self.sink)
                    row |= out
                    # any evaluator's eval/<task>/<measure> joins summary.json's "final", latest
                    # value kept (a plugin's too, with nothing to write for it)
                    state.final_eval |= {k: v for k, v in out.items() if k.startswith("eval/")}
                self.sink.metrics(it, row)
                phases = {"collect": t1 - tw, "update": t2 - t1 + (tw - t0),
                          "evaluate_and_record": time.perf_counter() - t2}
                self._write_timing(it, phases)
                state.iteration = it + 1
                if progress is not None:
                    progress(it, row | {"wall_time": self.clock()})
                if stop.signum is not None and it + 1 < run.iterations:
                    self.checkpoint()
                    raise Interrupted(stop.signum)
                if (it + 1) % run.checkpoint_every == 0 or it + 1 == run.iterations:
                    self.checkpoint()

    def _train_success(self, batch: Trajectories | None) -> dict[str, float]:
        if batch is None:
            return {}
        return {f"train/{t.name}/success": batch.success[batch.task == t.index].float().mean().item()
                for t in self.suite.spec.tasks}

    def _write_timing(self, it: int, phases: Mapping[str, float]) -> None:
        self.sink.timing(it, {"wall_time": self.clock()}
                         | {f"{k}_s": round(v, 6) for k, v in phases.items()})
        for k, v in phases.items():
            self.state.phase_seconds[k] = self.state.phase_seconds.get(k, 0.0) + v

    def checkpoint(self) -> None:
        self.state.wall_offset = self.clock()
        save_checkpoint(self.path / "checkpoint.pt", self.algo, self.state,
                        {"collect": self.collect_gen, "eval": self.eval_gen})

    def run(self, progress: ProgressFn | None = None) -> dict[str, Any]:
        """:meth:`learn`, then the summary (written also when the run fails or is interrupted)."""
        status = "complete"
        interrupted: Interrupted | None = None
        try:
            self.learn(progress)
        except (Interrupted, KeyboardInterrupt) as exc:
            status = "interrupted"
            interrupted = exc if isinstance(exc, Interrupted) else Interrupted(signal.SIGINT)
        except BaseException:
            status = "failed"
            raise
        finally:
            summary = self.summary(status)
            try:
                try:
                    atomic_write_text(self.path / "summary.json",
                                      json.dumps(summary, indent=2) + "\n")
                finally:
                    self.sink.close()
            finally:
                close_all(self.evaluators)
                self.env.close()
        if interrupted is not None:
            raise interrupted
        return summary

    def summary(self, status: str) -> dict[str, Any]:
        run_spec, run, state = self.run_spec, self.run_cfg, self.state
        names = [t.name for t in self.suite.spec.tasks]
        final = state.final_eval
        return {
            "status": status, "algo": run_spec.algo, "label": run_spec.name,
            "suite": run_spec.suite, "seed": run_spec.seed, "iterations": run.iterations,
            "completed_iterations": state.iteration, "env_steps": state.env_steps,
            "wall_time": self.clock(), "phase_seconds": dict(state.phase_seconds),
            "eval_trials": run.eval_trials, "success_bar": run.success_bar,
            "final": {n: {k.split("/")[-1]: v for k, v in final.items()
                          if k.startswith(f"eval/{n}/")} for n in names},
            "final_at_bar": bool(final) and at_bar(final, names, run.success_bar),
            "first_bar": state.first_bar, "bar_held": state.bar_held, "bar_hold": run.bar_hold,
            "demos": str(self.demo_file), "run_dir": str(self.path),
            "recording": str(self.path / "recording.rrd"), "recording_segments": state.segments,
        } | ({"held_out": {t.name: {k.split("/")[-1]: v for k, v in final.items()
                                    if k.startswith(f"eval/{t.name}/")}
                           for t in self.suite.spec.held_out}} if self.suite.spec.held_out else {})
