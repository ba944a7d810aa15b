"""Rendered greedy episodes for the MuJoCo suites (reacher2, the Meta-World suites)."""

from __future__ import annotations

import gc
import os
import sys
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
        # A renderer that fails half-built (no libOSMesa behind MUJOCO_GL=osmesa with PyOpenGL
        # 4, which defers the missing library to the first call) leaves objects whose
        # destructors raise (mujoco's GLContext, gymnasium's viewer); Python would print each
        # as an "Exception ignored" traceback. They are held back while the episode is drawn,
        # dropped if it failed and passed on if it did not.
        held: list[Any] = []
        hook = sys.unraisablehook
        sys.unraisablehook = held.append
        try:
            frames, why = self._draw(make_env, policy, context, seed, horizon, stride)
            if why is not None:
                gc.collect()
        finally:
            sys.unraisablehook = hook
        if why is not None:
            return self._fail(why)
        for unraisable in held:
            hook(unraisable)
        return frames

    @staticmethod
    def _draw(make_env: Callable[[], Any], policy: Policy, context: torch.Tensor, seed: int,
              horizon: int, stride: int) -> tuple[np.ndarray | None, str | None]:
        """(frames, None), or (None, why) where OpenGL (EGL/OSMesa/GLFW) is missing."""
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
            return np.stack(frames).astype(np.uint8), None
        except Exception as exc:
            return None, f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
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
