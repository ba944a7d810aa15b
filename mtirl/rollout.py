"""Batched collection of whole episodes from a vector env with a policy."""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

import gymnasium as gym
import numpy as np
import torch

from mtirl.api import Policy, Trajectories
from mtirl.errors import PluginLoadError

TerminalMode = Literal["absorbing", "goal_row", "none"]

_RUNNING, _ROW_DUE, _ABSORBING, _FINISHED = 0, 1, 2, 3


def _check_env_output(env, obs, info, where: str, *rest) -> None:
    """A suite's environment must return arrays of the sizes and types its spaces promise."""
    n = env.num_envs
    want = (n, *env.single_observation_space.shape)
    name = type(env).__name__
    if np.shape(obs) != want:
        raise PluginLoadError(f"environment {name} returned observations of shape "
                              f"{np.shape(obs)} from {where}(), expected {want}")
    dtype = getattr(obs, "dtype", None)
    if dtype != np.float32:
        raise PluginLoadError(f"environment {name} returned {dtype} observations from {where}(); "
                              "mtirl needs float32 (cast them in the suite)")
    if "success" not in info:
        raise PluginLoadError(f"environment {name} gives no info['success'] from {where}()")
    for label, arr in zip(("reward", "terminated", "truncated"), rest):
        if np.shape(arr) != (n,):
            raise PluginLoadError(f"environment {name} returned {label} of shape {np.shape(arr)} "
                                  f"from {where}(), expected ({n},)")


def collect(env: gym.vector.VectorEnv, policy: Policy, context: torch.Tensor, *, horizon: int,
            terminal: TerminalMode, deterministic: bool, generator: torch.Generator | None,
            seed: int | None = None, options: dict[str, Any] | None = None,
            positions: list[np.ndarray] | None = None,
            ends: dict[str, torch.Tensor] | None = None) -> Trajectories:
    """Run one episode in every slot of `env` (reset first) and return them padded to `horizon`.

    See :class:`mtirl.api.Trajectories` for how terminal states are padded under each `terminal`
    mode. If `positions` is a list and the environment gives ``info["position"]``, the
    per-step position arrays are appended to it (for drawing rollouts). If `ends` is a dict it
    receives what the padding hides: ``final_obs`` [N, d], the state each episode ended in, and
    ``terminated`` [N], whether the environment terminated it (for exporting episodes whole).
    """
    obs, info = env.reset(seed=seed, options=options)
    n = env.num_envs
    _check_env_output(env, obs, info, "reset")
    task = torch.as_tensor(np.asarray(env.task_ids), dtype=torch.int64)
    d = int(np.prod(env.single_observation_space.shape))
    discrete = isinstance(env.single_action_space, gym.spaces.Discrete)
    out = Trajectories.zeros(horizon, n, d, None if discrete else
                             int(np.prod(env.single_action_space.shape)), context.shape[1])
    # the bookkeeping runs on numpy views of the output's tensors (the same memory): a numpy
    # operation on a few hundred slots costs a fraction of a torch call's fixed cost
    obs_buf, act_buf, valid, absorbing = (x.numpy() for x in (out.obs, out.actions, out.valid,
                                                              out.absorbing))
    done, reward, success, length = (x.numpy() for x in (out.done, out.reward, out.success,
                                                         out.length))
    state = np.full(n, _RUNNING)
    terminated = np.zeros(n, dtype=bool)
    cur = np.asarray(obs, dtype=np.float32)
    if positions is not None and "position" not in info:
        positions = None
    if positions is not None:
        positions.append(np.asarray(info["position"]).copy())

    for t in range(horizon):
        running = state == _RUNNING
        row = state == _ROW_DUE
        absb = state == _ABSORBING
        acting = running | row
        # (a slot the environment truncated keeps the real next state written below)
        obs_buf[t] = np.where(acting[:, None], cur, obs_buf[t])
        absorbing[t] = absb
        valid[t] = acting | absb
        actions = policy.act(torch.as_tensor(cur), context, deterministic=deterministic,
                             generator=generator)
        env_actions = actions.numpy()
        keep = acting.reshape(-1, *([1] * (env_actions.ndim - 1)))
        act_buf[t] = np.where(keep, env_actions, np.zeros_like(env_actions))
        done[t] = row
        state[row] = _FINISHED
        if not running.any():
            continue
        nxt, r, term, trunc, info = env.step(env_actions)
        _check_env_output(env, nxt, info, "step", r, term, trunc)
        if positions is not None:
            positions.append(np.asarray(info["position"]).copy())
        term = np.asarray(term, dtype=bool) & running
        trunc = np.asarray(trunc, dtype=bool) & running
        terminated |= term
        reward[t] = np.where(running, np.asarray(r, dtype=np.float32), np.float32(0.0))
        length += running
        success |= np.asarray(info["success"], dtype=bool) & running
        cur = np.where(running[:, None], np.asarray(nxt, dtype=np.float32), cur)
        if terminal == "none":
            done[t] |= term
            state[term] = _FINISHED
        elif terminal == "goal_row":
            state[term] = _ROW_DUE
        else:
            state[term] = _ABSORBING
        # An episode cut short by the environment's own time limit is bootstrapped from obs[t+1].
        early = trunc & ~term
        if t + 1 < horizon and early.any():
            obs_buf[t + 1][early] = cur[early]
            state[early] = _FINISHED

    done[horizon - 1] |= state == _ROW_DUE  # goal reached on the last step: no room for the row
    running = state == _RUNNING
    obs_buf[horizon] = np.where(running[:, None], cur, obs_buf[horizon])
    absorbing[horizon] = state == _ABSORBING
    if ends is not None:
        ends["final_obs"], ends["terminated"] = torch.from_numpy(cur.copy()), torch.from_numpy(terminated)
    return dataclasses.replace(out, task=task, context=context.to(torch.float32))
