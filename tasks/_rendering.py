"""Rendered greedy episodes for the MuJoCo suites (reacher2, the Meta-World suites)."""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from mtirl.api import Policy

_DISABLED = ("disable", "disabled", "off", "false", "0")


class EpisodeRenderer:
    """Draws one greedy episode of a freshly built environment; where OpenGL is missing (or
    ``MUJOCO_GL`` disables it) it warns once and returns None from then on."""

    def __init__(self, suite_name: str) -> None:
        self.suite_name = suite_name
        self.failed = False

    def __call__(self, make_env: Callable[[], Any], policy: Policy, context: torch.Tensor,
                 seed: int, horizon: int, stride: int = 1) -> np.ndarray | None:
        """uint8 frames [F, H, W, 3]: the start, every `stride`-th step and the episode's last
        step (it ends when the environment terminates or truncates, or after `horizon` steps)."""
        if self.failed:
            return None
        if os.environ.get("MUJOCO_GL", "").lower() in _DISABLED:
            return self._fail(f"MUJOCO_GL={os.environ['MUJOCO_GL']}")
        env = None
        try:
            env = make_env()
            obs, _ = env.reset(seed=seed)
            frames = [env.render()]
            for t in range(1, horizon + 1):
                action = policy.act(torch.as_tensor(obs)[None], context, deterministic=True)
                obs, _, term, trunc, _ = env.step(action[0].numpy())
                last = term or trunc or t == horizon
                if last or t % stride == 0:
                    frames.append(env.render())
                if last:
                    break
            return np.stack(frames).astype(np.uint8)
        except Exception as exc:  # no OpenGL (EGL/OSMesa/GLFW) here: skip the images
            return self._fail(f"{type(exc).__name__}: "
                              f"{str(exc).splitlines()[0] if str(exc) else ''}")
        finally:
            if env is not None:
                try:
                    env.close()
                except Exception:
                    pass

    def _fail(self, why: str) -> None:
        self.failed = True
        warnings.warn(f"{self.suite_name}: rendering unavailable, evaluation images skipped ({why})",
                      RuntimeWarning, stacklevel=4)
