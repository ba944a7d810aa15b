"""Trust region policy optimisation (Schulman et al. 2015), one natural-gradient step.

maximise_theta  L(theta) = E[ pi_theta(a|s,c) / pi_old(a|s,c) * A ]
subject to      E[ KL(pi_old || pi_theta) ] <= max_kl

The step direction x solves F x = g by conjugate gradient, with F the Fisher matrix (the KL's
Hessian, applied as a Hessian-vector product by autograd or written out as J^T M J v, plus
`damping` I). The full step scales x to the
trust-region boundary, sqrt(2 max_kl / x^T F x) x; a backtracking line search halves it until the
surrogate improves and the KL stays within max_kl, or leaves the parameters unchanged.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch.distributions import Distribution, kl_divergence
from torch.nn.utils import parameters_to_vector, vector_to_parameters

from mtirl.generator.fisher import AnalyticFisher, UnsupportedPolicy
from mtirl.generator.policies import ConditionedPolicy


def conjugate_gradient(fvp: Callable[[torch.Tensor], torch.Tensor], b: torch.Tensor,
                       iters: int, tol: float = 1e-10) -> torch.Tensor:
    """Approximately solve F x = b."""
    x = torch.zeros_like(b)
    r = b.clone()
    p = b.clone()
    rr = r.dot(r)
    for _ in range(iters):
        fp = fvp(p)
        alpha = rr / (p.dot(fp) + 1e-12)
        x += alpha * p
        r -= alpha * fp
        rr_new = r.dot(r)
        if rr_new < tol:
            break
        p = r + (rr_new / rr) * p
        rr = rr_new
    return x


def _analytic_fisher(policy: ConditionedPolicy, obs: torch.Tensor, context: torch.Tensor,
                     params: list[torch.nn.Parameter], *, required: bool) -> AnalyticFisher | None:
    """The analytic Fisher of `policy` on the batch, or None where the policy is not one it
    knows (raised instead when `required`)."""
    try:
        return AnalyticFisher(policy, obs, context, params)
    except UnsupportedPolicy:
        if required:
            raise
        return None


def trpo_step(policy: ConditionedPolicy, obs: torch.Tensor, context: torch.Tensor,
              actions: torch.Tensor, advantages: torch.Tensor, *, max_kl: float, damping: float,
              cg_iters: int, backtrack_steps: int, backtrack_ratio: float = 0.5,
              fvp_samples: int = 0, generator: torch.Generator | None = None,
              fvp: str = "auto") -> dict[str, float]:
    """One TRPO update on flat batches (obs [B, d], context [B, k], actions, advantages [B]).

    With `fvp_samples` > 0, Fisher-vector products use that many randomly chosen samples (the
    usual subsampled-Fisher economy); the gradient, surrogate and KL check use the whole batch.
    `fvp` is how F v is computed: ``autograd``, the KL's Hessian by double backward, or
    ``analytic``, J^T M J v through the policy's layers (:mod:`mtirl.generator.fisher`; the same
    matrix to rounding, in fewer matrix products), or ``auto`` (the default): analytic where
    the policy is one it knows (the MLP Gaussian and categorical policies), autograd otherwise.

    Returns the step's metrics; for a policy whose ``log_prob`` is its distribution's they
    include ``gen/entropy``, the mean entropy of the policy the step leaves, read off the line
    search's last pass (the learner takes it from there instead of running the network again).
    """
    params = [p for p in policy.parameters() if p.requires_grad]
    # a policy whose log_prob is its distribution's reads the surrogate and the KL off one
    # forward pass (pi_theta and pi_old at the start, pi_new at each step of the line search):
    # the numbers of separate passes, to the bit, in fewer passes
    shared = type(policy).log_prob is ConditionedPolicy.log_prob
    if shared:
        dist, old_dist = policy.distribution_and_fixed(obs, context)
    else:
        dist = None
        with torch.no_grad():
            old_dist = policy.distribution(obs, context)
    with torch.no_grad():
        old_logp = old_dist.log_prob(actions)

    def surrogate(dist: Distribution | None) -> torch.Tensor:
        """L(theta) with log pi_theta(a|s,c) read off `dist` (the policy's distribution now)
        where the policy's log_prob is its distribution's, else from its own log_prob."""
        logp = dist.log_prob(actions) if shared else policy.log_prob(obs, context, actions)
        return (torch.exp(logp - old_logp) * advantages).mean()

    def mean_kl() -> torch.Tensor:
        return kl_divergence(old_dist, policy.distribution(obs, context)).mean()

    loss = surrogate(dist)
    g = parameters_to_vector(torch.autograd.grad(loss, params))
    if not torch.isfinite(g).all() or g.abs().max() == 0:
        return {"gen/kl": 0.0, "gen/surrogate_gain": 0.0, "gen/step_accepted": 0.0}

    if 0 < fvp_samples < obs.shape[0]:
        idx = torch.randperm(obs.shape[0], generator=generator)[:fvp_samples]
        sub_obs, sub_context = obs[idx], context[idx]
    else:
        sub_obs, sub_context = obs, context
    if fvp not in ("auto", "analytic", "autograd"):
        raise ValueError(f"fvp must be auto, autograd or analytic, not {fvp!r}")
    fisher = None if fvp == "autograd" else _analytic_fisher(
        policy, sub_obs, sub_context, params, required=fvp == "analytic")
    if fisher is not None:

        def fisher_vector(v: torch.Tensor, fisher: AnalyticFisher = fisher) -> torch.Tensor:
            return fisher(v) + damping * v
    else:
        if sub_obs is obs:
            kl = mean_kl()
        else:
            with torch.no_grad():
                sub_old = policy.distribution(sub_obs, sub_context)
            kl = kl_divergence(sub_old, policy.distribution(sub_obs, sub_context)).mean()
        grad_kl = parameters_to_vector(torch.autograd.grad(kl, params, create_graph=True))

        def fisher_vector(v: torch.Tensor) -> torch.Tensor:
            hv = torch.autograd.grad(grad_kl.dot(v), params, retain_graph=True)
            return parameters_to_vector(hv) + damping * v

    step_dir = conjugate_gradient(fisher_vector, g, cg_iters)
    shs = step_dir.dot(fisher_vector(step_dir))
    full_step = torch.sqrt(2 * max_kl / (shs + 1e-12)) * step_dir
    old_params = parameters_to_vector(params).detach()
    base = loss.item()
    with torch.no_grad():
        frac = 1.0
        for _ in range(backtrack_steps):
            vector_to_parameters(old_params + frac * full_step, params)
            new = policy.distribution(obs, context)
            new_kl = kl_divergence(old_dist, new).mean().item()
            gain = surrogate(new).item() - base
            if new_kl <= max_kl and gain > 0:
                out = {"gen/kl": new_kl, "gen/surrogate_gain": gain, "gen/step_accepted": 1.0,
                       "gen/step_fraction": frac}
                return out | ({"gen/entropy": new.entropy().mean().item()} if shared else {})
            frac *= backtrack_ratio
        vector_to_parameters(old_params, params)
    return {"gen/kl": 0.0, "gen/surrogate_gain": 0.0, "gen/step_accepted": 0.0,
            "gen/step_fraction": 0.0} | ({"gen/entropy": old_dist.entropy().mean().item()}
                                         if shared else {})
