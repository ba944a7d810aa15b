"""Fisher-vector products of a conditioned policy's mean KL, written out for its MLP.

TRPO's step solves F x = g with F the Hessian of the mean KL(pi_old || pi_theta) at
theta = theta_old, which is the Fisher matrix of the policy's distribution. For an output u(s, c)
of the network (a Gaussian's mean mu, a softmax's logits z) with Jacobian J = du/dtheta,

    F v = (1/N) sum_i J_i^T M_i J_i v

where M is the Fisher of the distribution in u:

- Gaussian, mean mu and state-independent log standard deviations s:
  M = diag(1 / sigma^2) on the mean, and the s block is 2 I (no cross term at theta_old), so
  F [v_net; v_s] = [(1/N) sum_i J_i^T diag(1/sigma^2) J_i v_net; 2 v_s];
- categorical with logits z: M = diag(p) - p p^T.

J v is one forward-mode pass through the layers (the tangent dz_l = dW_l x_l + db_l + W_l dx_l,
dx_{l+1} = a'(z_l) dz_l, with a' the leaky ReLU's slope of the saved pre-activation) and J^T u one
backward pass (dW_l = g_l^T x_l); the forward pass itself runs once per TRPO step, not per
product. That replaces autograd's double backward through the KL's gradient, the same matrix
to rounding (``generator.fvp = autograd`` keeps that path, whose results are the earlier
releases' bit for bit; the default, ``auto``, takes this one wherever the policy is one it
knows, and autograd's otherwise). Rows the batch repeats (a grid's few hundred distinct (s, c)
inputs) are taken once each, weighted by their count.
"""

from __future__ import annotations

import torch
from torch import nn

from mtirl.generator.policies import CategoricalPolicy, ConditionedPolicy, GaussianPolicy, policy_input
from mtirl.nets import UniqueRowsMLP, unique_row_groups


class UnsupportedPolicy(TypeError):
    """The policy is not one whose Fisher is written out here (its class, its layers or its
    trainable parameters); ``generator.fvp = auto`` then takes autograd's double backward."""


class AnalyticFisher:
    """v -> F v at the policy's current parameters on a fixed batch (obs [B, d], context [B, k]),
    in the order of `params` (the policy's trainable parameters, as parameters_to_vector takes
    them)."""

    def __init__(self, policy: ConditionedPolicy, obs: torch.Tensor, context: torch.Tensor,
                 params: list[nn.Parameter]) -> None:
        if not isinstance(policy, (GaussianPolicy, CategoricalPolicy)):
            raise UnsupportedPolicy(f"no analytic Fisher for {type(policy).__name__}")
        layers = list(policy.net)
        self.linears: list[nn.Linear] = [m for m in layers if isinstance(m, nn.Linear)]
        slopes = [m.negative_slope for m in layers if isinstance(m, nn.LeakyReLU)]
        if len(slopes) != len(self.linears) - 1 or len(layers) != 2 * len(self.linears) - 1:
            raise UnsupportedPolicy("the analytic Fisher needs Linear layers with a leaky ReLU "
                                    "between")
        with torch.no_grad():
            x = policy_input(obs, context)
            x = x.reshape(-1, x.shape[-1])
            n = x.shape[0]
            weight = None
            groups = unique_row_groups(x) if isinstance(policy.net, UniqueRowsMLP) else None
            if groups is not None:
                first, inverse = groups
                x = x.index_select(0, first)
                weight = torch.bincount(inverse, minlength=x.shape[0]).to(x.dtype).unsqueeze(-1)
            # the forward pass, its layer inputs and the activations' slopes kept
            self.inputs: list[torch.Tensor] = []
            self.slopes: list[torch.Tensor] = []
            for i, lin in enumerate(self.linears):
                self.inputs.append(x)
                z = nn.functional.linear(x, lin.weight, lin.bias)
                if i < len(slopes):
                    s = torch.where(z > 0, 1.0, slopes[i]).to(z.dtype)
                    self.slopes.append(s)
                    x = z * s
                else:
                    x = z
            # M / N per row (the row's count folded in), as a function on output tangents
            scale = (weight if weight is not None else torch.ones(x.shape[0], 1)) / n
            if isinstance(policy, GaussianPolicy):
                self.log_std = policy.log_std
                inv_var = torch.exp(-2 * policy.log_std.detach())
                self._m = scale * inv_var
                self.probs = None
            else:
                self.log_std = None
                self.probs = torch.softmax(x, -1)
                self._m = scale
        order = {id(p): i for i, p in enumerate(params)}
        mine = [p for lin in self.linears for p in (lin.weight, lin.bias)]
        if self.log_std is not None:
            mine.append(self.log_std)
        if sorted(order.get(id(p), -1) for p in mine) != list(range(len(params))):
            raise UnsupportedPolicy("the analytic Fisher needs exactly the policy's layers as "
                                    "parameters")
        self.params = params
        self.slots = [order[id(p)] for p in mine]

    def __call__(self, v: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            pieces = list(torch.split(v, [p.numel() for p in self.params]))
            parts = [pieces[i].view_as(self.params[i]) for i in self.slots]
            # J v: the tangent through the layers
            dx = None
            for i, lin in enumerate(self.linears):
                dw, db = parts[2 * i], parts[2 * i + 1]
                dz = torch.addmm(db, self.inputs[i], dw.t())
                if dx is not None:
                    dz = dz.addmm_(dx, lin.weight.t())
                dx = dz * self.slopes[i] if i < len(self.slopes) else dz
            # M J v / N
            if self.probs is None:
                g = dx * self._m
            else:
                p = self.probs
                g = self._m * p * (dx - (p * dx).sum(-1, keepdim=True))
            # J^T (M J v / N): back through the layers
            out: list[torch.Tensor] = [torch.empty(0)] * len(parts)
            for i in range(len(self.linears) - 1, -1, -1):
                x = self.inputs[i]
                # the weight gradient as (x^T g)^T: the faster order when x is the thin input
                out[2 * i] = (x.t() @ g).t() if x.shape[1] < g.shape[1] else g.t() @ x
                out[2 * i + 1] = g.sum(0)
                if i > 0:
                    g = (g @ self.linears[i].weight) * self.slopes[i - 1]
            if self.log_std is not None:
                out[-1] = 2.0 * parts[-1]
            flat = [torch.empty(0)] * len(self.params)
            for slot, piece in zip(self.slots, out):
                flat[slot] = piece.reshape(-1)
            return torch.cat(flat)
