"""Expert demonstrations: generated with a suite's expert, cached as ``.npz`` (no pickles)."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mtirl.api import Suite, Trajectories
from mtirl.config import to_dict
from mtirl.errors import MtirlError
from mtirl.rollout import TerminalMode, collect

FORMAT = 1


def cache_dir() -> Path:
    """``$MTIRL_CACHE`` if set, else ``~/.cache/mtirl``."""
    root = os.environ.get("MTIRL_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "mtirl"


def demo_key(suite: Suite, per_task: int, seed: int, terminal: str) -> dict[str, Any]:
    key = {"format": FORMAT, "suite": suite.spec.name, "suite_config": to_dict(suite.config),
           "per_task": per_task, "seed": seed, "terminal": terminal}
    versions = suite.versions()
    if versions:  # absent for pure-Python suites, whose cache names stay as they were
        key["versions"] = dict(versions)
    return key


def demo_path(suite: Suite, per_task: int, seed: int, terminal: str) -> Path:
    key = demo_key(suite, per_task, seed, terminal)
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:10]
    name = f"{suite.spec.name}-{per_task}per-task-seed{seed}-{terminal}-{digest}.npz"
    return cache_dir() / "demos" / name


def make_demos(suite: Suite, per_task: int, seed: int, terminal: TerminalMode,
               ends: dict[str, torch.Tensor] | None = None) -> Trajectories:
    """`per_task` expert episodes of every task from the suite's random starts (`ends`: see
    :func:`mtirl.rollout.collect`)."""
    env = suite.make_env(per_task, seed)
    try:
        task = torch.as_tensor(np.asarray(env.task_ids), dtype=torch.int64)
        context = suite.spec.contexts(task)
        return collect(env, suite.expert(), context, horizon=suite.spec.horizon, terminal=terminal,
                       deterministic=False, generator=torch.Generator().manual_seed(seed), seed=seed,
                       ends=ends)
    finally:
        env.close()


def save_demos(path: Path, demos: Trajectories, key: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")  # two writers never share one
    with tmp.open("wb") as fh:
        np.savez_compressed(fh, meta=np.array(json.dumps(key)), **demos.to_numpy())
    os.replace(tmp, path)


def load_demos(path: Path, *, user_file: bool = True) -> tuple[Trajectories, dict[str, Any]]:
    """Read a demonstration ``.npz`` file -> (trajectories, the key it was generated under).

    `user_file` is False only for files in the cache: those are mtirl's own and regenerable, so
    only their messages advise deleting them; a file the user supplied is never to be deleted."""
    advice = "; delete it to regenerate" if not user_file else ""
    if path.is_dir():
        raise MtirlError(f"demonstration file {path} is a directory, not an .npz file{advice}")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise MtirlError(f"demonstration file {path} does not exist") from None
    except Exception as exc:
        raise MtirlError(f"demonstration file {path} is unreadable ({type(exc).__name__}: "
                         f"{exc}){advice}") from None
    try:
        meta = json.loads(str(arrays.pop("meta"))) if "meta" in arrays else {}
    except json.JSONDecodeError:
        raise MtirlError(f"demonstration file {path} is malformed: unreadable metadata{advice}") from None
    actions = arrays.get("actions")
    if actions is not None and actions.ndim == 2 and not np.issubdtype(actions.dtype, np.integer):
        raise MtirlError(f"demonstration file {path} is malformed: actions [T, N] are "
                         f"{actions.dtype}; discrete actions are int64 indices (continuous ones "
                         f"float32 [T, N, a]){advice}")
    try:
        return Trajectories.from_numpy(arrays), meta
    except MtirlError as exc:
        raise MtirlError(f"demonstration file {path} is malformed: {exc}{advice}") from None


def validate_demos(demos: Trajectories, suite: Suite, path: Path) -> None:
    """Check a demonstration batch against the suite: sizes, task ids, action range."""
    spec = suite.spec

    def bad(why: str) -> MtirlError:
        return MtirlError(f"demonstration file {path} is malformed: {why}")

    if demos.obs.shape[-1] != spec.obs_dim:
        raise bad(f"observations have {demos.obs.shape[-1]} numbers, suite {spec.name} has {spec.obs_dim}")
    if demos.horizon != spec.horizon:
        raise bad(f"episodes are padded to {demos.horizon} steps, the suite's horizon is {spec.horizon}")
    if demos.n_episodes == 0:
        raise bad("it holds no episodes")
    if (demos.task < 0).any() or (demos.task >= spec.n_tasks).any():
        raise bad(f"task ids {sorted(set(demos.task.tolist()))} are outside 0..{spec.n_tasks - 1}")
    if not torch.isfinite(demos.obs).all():
        raise bad("observations hold NaN or infinity")
    if spec.discrete:
        if demos.actions.dtype != torch.int64:
            kind = "floats" if demos.actions.is_floating_point() else f"dtype {demos.actions.dtype}"
            raise bad(f"actions are {kind}; {spec.name} has discrete actions, stored as int64 "
                      f"indices 0..{spec.action_dim - 1}")
        acted = demos.actions[demos.acted]
        if (acted < 0).any() or (acted >= spec.action_dim).any():
            raise bad(f"actions outside 0..{spec.action_dim - 1}")
    elif not torch.isfinite(demos.actions[demos.acted]).all():
        raise bad("actions hold NaN or infinity")


def get_demos(suite: Suite, per_task: int, seed: int, terminal: TerminalMode) -> tuple[Trajectories, Path]:
    """Load the cached demonstrations for this key, generating and caching them if absent.

    A cached file that cannot be read or does not fit the suite is an error (the file is left
    in place for inspection; delete it to regenerate)."""
    demos, path, _ = get_demos_info(suite, per_task, seed, terminal)
    return demos, path


def get_demos_info(suite: Suite, per_task: int, seed: int,
                   terminal: TerminalMode) -> tuple[Trajectories, Path, bool]:
    """As :func:`get_demos`, plus whether the file was generated now (True) or found in the
    cache (False), so a caller can tell the user that something was written to the cache."""
    path = demo_path(suite, per_task, seed, terminal)
    if path.exists():
        demos, meta = load_demos(path, user_file=False)
        try:
            validate_demos(demos, suite, path)
        except MtirlError as exc:
            raise MtirlError(f"{exc}; delete it to regenerate") from None
        if meta == demo_key(suite, per_task, seed, terminal):
            return demos, path, False
    demos = make_demos(suite, per_task, seed, terminal)
    save_demos(path, demos, demo_key(suite, per_task, seed, terminal))
    return demos, path, True
