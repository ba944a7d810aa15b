"""Adam, written out: the same arithmetic as ``torch.optim.Adam`` without its start-up cost.

torch's optimisers import ``torch._dynamo`` the first time one is built (2.3-2.5 s on a laptop
CPU, longer than a whole grid2 run's first iterations). mtirl's networks are small and live on
the CPU, where torch runs Adam one parameter tensor at a time (its "single-tensor" path); this
class performs exactly that path's operations in the same order, so its parameters match
``torch.optim.Adam``'s bit for bit (tests/unit/test_optim.py checks it), and its
:meth:`state_dict` has torch's layout, so checkpoints load in either.

Adam (Kingma and Ba, 2015), per parameter tensor theta with gradient g at step t:

    m_t = beta1 m_{t-1} + (1 - beta1) g                 (written m.lerp_(g, 1 - beta1))
    v_t = beta2 v_{t-1} + (1 - beta2) g^2
    theta <- theta - lr / (1 - beta1^t) * m_t / (sqrt(v_t) / sqrt(1 - beta2^t) + eps)
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch


class Adam:
    """Adam with torch's defaults (no weight decay, no AMSGrad) over a fixed list of tensors."""

    def __init__(self, params: Iterable[torch.Tensor], lr: float = 1e-3,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8) -> None:
        self.params = [p for p in params]
        if not self.params:
            raise ValueError("Adam got no parameters")
        self.lr, self.betas, self.eps = float(lr), (float(betas[0]), float(betas[1])), float(eps)
        self.state: dict[int, dict[str, Any]] = {}

    def zero_grad(self) -> None:
        """Drop the gradients (torch's default ``set_to_none=True``)."""
        for p in self.params:
            p.grad = None

    @torch.no_grad()
    def step(self) -> None:
        beta1, beta2 = self.betas
        live = [i for i, p in enumerate(self.params) if p.grad is not None]
        if live and all(i in self.state for i in live) and len(
                {self.state[i]["step"] for i in live}) == 1:
            self._step_together(live)
            return
        for i, p in enumerate(self.params):
            grad = p.grad
            if grad is None:
                continue
            state = self.state.get(i)
            if state is None:
                keep = torch.preserve_format
                state = self.state[i] = {"step": 0.0,
                                         "exp_avg": torch.zeros_like(p, memory_format=keep),
                                         "exp_avg_sq": torch.zeros_like(p, memory_format=keep)}
            state["step"] += 1.0
            step = state["step"]
            exp_avg, exp_avg_sq = state["exp_avg"], state["exp_avg_sq"]
            exp_avg.lerp_(grad, 1 - beta1)
            exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
            step_size = self.lr / (1 - beta1**step)
            bias_correction2_sqrt = (1 - beta2**step) ** 0.5
            denom = (exp_avg_sq.sqrt() / bias_correction2_sqrt).add_(self.eps)
            p.addcdiv_(exp_avg, denom, value=-step_size)

    def _step_together(self, live: list[int]) -> None:
        """The same operations on every tensor at once (torch's ``_foreach`` ops, which on the
        CPU apply the single-tensor kernels tensor by tensor): one call per operation instead
        of one per tensor. Used when every tensor with a gradient has taken the same number of
        steps, as it does in every update here."""
        beta1, beta2 = self.betas
        params = [self.params[i] for i in live]
        grads = [p.grad for p in params]
        states = [self.state[i] for i in live]
        for s in states:
            s["step"] += 1.0
        step = states[0]["step"]
        exp_avgs = [s["exp_avg"] for s in states]
        exp_avg_sqs = [s["exp_avg_sq"] for s in states]
        torch._foreach_lerp_(exp_avgs, grads, 1 - beta1)
        torch._foreach_mul_(exp_avg_sqs, beta2)
        torch._foreach_addcmul_(exp_avg_sqs, grads, grads, value=1 - beta2)
        step_size = self.lr / (1 - beta1**step)
        bias_correction2_sqrt = (1 - beta2**step) ** 0.5
        denoms = torch._foreach_sqrt(exp_avg_sqs)
        torch._foreach_div_(denoms, bias_correction2_sqrt)
        torch._foreach_add_(denoms, self.eps)
        torch._foreach_addcdiv_(params, exp_avgs, denoms, value=-step_size)

    def state_dict(self) -> dict[str, Any]:
        """torch.optim.Adam's layout: per-parameter ``step`` (a float32 tensor), ``exp_avg``,
        ``exp_avg_sq``, and one parameter group."""
        state = {i: {"step": torch.tensor(s["step"], dtype=torch.float32),
                     "exp_avg": s["exp_avg"].clone(), "exp_avg_sq": s["exp_avg_sq"].clone()}
                 for i, s in self.state.items()}
        group = {"lr": self.lr, "betas": self.betas, "eps": self.eps, "weight_decay": 0,
                 "amsgrad": False, "maximize": False, "foreach": None, "capturable": False,
                 "differentiable": False, "fused": None, "decoupled_weight_decay": False,
                 "params": list(range(len(self.params)))}
        return {"state": state, "param_groups": [group]}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Load a state saved by this class or by ``torch.optim.Adam`` (one parameter group)."""
        groups = state_dict["param_groups"]
        if len(groups) != 1 or len(groups[0]["params"]) != len(self.params):
            raise ValueError(f"optimiser state for {sum(len(g['params']) for g in groups)} "
                             f"parameters in {len(groups)} groups; this Adam has "
                             f"{len(self.params)} in one")
        group = groups[0]
        self.lr, self.eps = float(group["lr"]), float(group["eps"])
        self.betas = (float(group["betas"][0]), float(group["betas"][1]))
        self.state = {}
        for position, key in enumerate(group["params"]):
            s = state_dict["state"].get(key)
            if s is None:
                continue
            p = self.params[position]
            self.state[position] = {"step": float(s["step"]),
                                    "exp_avg": s["exp_avg"].to(p.dtype).clone(),
                                    "exp_avg_sq": s["exp_avg_sq"].to(p.dtype).clone()}
