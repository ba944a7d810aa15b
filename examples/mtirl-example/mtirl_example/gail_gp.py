"""Conditional GAIL with a gradient penalty on the discriminator (Gulrajani et al. 2017, as used
for imitation by Kostrikov et al. 2019).

    D(s,a,c) = sigmoid(logit(s,a,c))                      expert = 1
    loss_D   = BCE + lambda_gp E_xhat[(||grad_xhat logit(xhat)|| - 1)^2],
               xhat = u x_expert + (1 - u) x_generated,  u ~ U(0, 1)
    R        = -log(1 - D)
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from mtirl.plugin import AdversarialConfig, AdversarialImitation, gail_reward, param

MTIRL_API = "0.2"  # the plugin API this module is built for: mtirl's registry refuses it elsewhere


@dataclass(frozen=True)
class GAILGPConfig(AdversarialConfig):
    """Settings of GAIL with a gradient penalty."""

    gp_weight: float = param(10.0, "lambda_gp, weight of the gradient penalty", ge=0.0)


class GAILGP(AdversarialImitation):
    """Task-conditioned GAIL whose discriminator carries a gradient penalty."""

    Config = GAILGPConfig
    disc_uses_context = True

    def __init__(self, setup, config: GAILGPConfig | None = None) -> None:
        super().__init__(setup, config or GAILGPConfig(), setup.spec.n_tasks)  # c = task one-hot
        self.gp_rng = torch.Generator().manual_seed(setup.seed + 31337)

    def logit(self, f, steps, log_pi):
        return f

    def pseudo_reward(self, f, steps, log_pi):
        return gail_reward(f)  # -log(1 - D)

    def disc_penalty(self, expert, generated):
        xe, xg = self.disc_input(expert), self.disc_input(generated)
        n = min(len(xe), len(xg))
        ie = torch.randint(len(xe), (n,), generator=self.gp_rng)
        ig = torch.randint(len(xg), (n,), generator=self.gp_rng)
        u = torch.rand(n, 1, generator=self.gp_rng)
        xhat = (u * xe[ie] + (1 - u) * xg[ig]).requires_grad_(True)
        (grad,) = torch.autograd.grad(self.disc(xhat).sum(), xhat, create_graph=True)
        return self.config.gp_weight * ((grad.norm(dim=-1) - 1) ** 2).mean()

    def extra_state(self):
        return {"gp_rng": self.gp_rng.get_state()}

    def load_extra_state(self, state):
        self.gp_rng.set_state(state["gp_rng"])
