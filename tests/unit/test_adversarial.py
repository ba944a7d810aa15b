import math

import pytest
import torch

from mtirl.adversarial_math import (
    airl_logit,
    airl_reward,
    discriminator_loss,
    linear_schedule,
    log_d,
    log_one_minus_d,
)

# Hand-computed: f = 0.5, pi = 0.25.
# D = e^0.5 / (e^0.5 + 0.25) = 1.6487213 / 1.8987213 = 0.8683324
F, PI = 0.5, 0.25
D = math.exp(F) / (math.exp(F) + PI)


def test_log_d_and_log_one_minus_d_match_hand_numbers():
    f = torch.tensor([F], dtype=torch.float64)
    lp = torch.log(torch.tensor([PI], dtype=torch.float64))
    assert D == pytest.approx(0.8683324, abs=1e-7)
    assert log_d(f, lp).item() == pytest.approx(math.log(0.8683324), abs=1e-6)
    assert log_one_minus_d(f, lp).item() == pytest.approx(math.log(1 - 0.8683324), abs=1e-6)
    # log D - log(1 - D) = f - log pi = 0.5 + 1.3862944
    assert (log_d(f, lp) - log_one_minus_d(f, lp)).item() == pytest.approx(1.8862944, abs=1e-6)
    assert airl_logit(f, lp).item() == pytest.approx(1.8862944, abs=1e-6)


def test_log_space_is_stable_where_exp_f_overflows():
    f = torch.tensor([200.0])
    lp = torch.tensor([-3.0])
    assert torch.isfinite(log_d(f, lp)).all() and torch.isfinite(log_one_minus_d(f, lp)).all()
    assert log_one_minus_d(f, lp).item() == pytest.approx(-203.0)


def test_reward_with_beta():
    f = torch.tensor([F])
    lp = torch.log(torch.tensor([PI]))
    # beta = 0.9: R = 0.5 - 0.1 * log 0.25 = 0.5 + 0.1386294
    assert airl_reward(f, lp, 0.9).item() == pytest.approx(0.6386294, abs=1e-6)
    # beta = 0: AIRL's pseudo-reward log D - log(1 - D)
    assert airl_reward(f, lp, 0.0).item() == pytest.approx(1.8862944, abs=1e-6)
    # beta = 1: the entropy term is gone, R = f
    assert airl_reward(f, lp, 1.0).item() == pytest.approx(0.5)
    # R = log D - log(1 - D) + beta log pi, term by term
    lhs = log_d(f, lp) - log_one_minus_d(f, lp) + 0.3 * lp
    assert airl_reward(f, lp, 0.3).item() == pytest.approx(lhs.item(), abs=1e-6)


def test_discriminator_loss_is_bce_with_expert_one():
    # expert logit 1.8862944 (D = 0.8683324), generator logit 0 (D = 0.5)
    loss = discriminator_loss(torch.tensor([1.8862944]), torch.tensor([0.0]))
    assert loss.item() == pytest.approx(-(math.log(0.8683324) + math.log(0.5)), abs=1e-6)


def test_linear_schedule_follows_paper_delta():
    # 0.9 -> 0.6 over 301 iterations: delta = -0.001 per iteration
    assert linear_schedule(0.9, 0.6, 0, 301) == pytest.approx(0.9)
    assert linear_schedule(0.9, 0.6, 100, 301) == pytest.approx(0.8)
    assert linear_schedule(0.9, 0.6, 300, 301) == pytest.approx(0.6)
    assert linear_schedule(0.9, None, 300, 301) == 0.9
