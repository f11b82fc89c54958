"""PPO parts: GAE on a hand-computed case, the clipped loss, one update lowers the loss."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from planners.rl.policy import CrowdAttnPolicy
from planners.rl.ppo import (
    Batch,
    PPOConfig,
    clipped_surrogate,
    compute_gae,
    gaussian_log_prob,
    ppo_loss,
    ppo_update,
)


def test_gae_hand_computed():
    g, lam = 0.9, 0.5
    rewards = np.array([[1.0], [0.0], [2.0]])
    values = np.array([[0.5], [1.0], [0.0]])
    dones = np.array([[False], [True], [False]])
    adv, ret = compute_gae(rewards, values, dones, np.array([4.0]), gamma=g, lam=lam)
    d2 = 2.0 + g * 4.0 - 0.0  # bootstraps from last_value
    d1 = 0.0 - 1.0  # episode ended: no bootstrap
    d0 = 1.0 + g * 1.0 - 0.5
    a1 = d1
    a0 = d0 + g * lam * a1
    np.testing.assert_allclose(adv[:, 0], [a0, a1, d2])
    np.testing.assert_allclose(ret[:, 0], [a0 + 0.5, a1 + 1.0, d2])


def test_clipped_surrogate_hand_computed():
    ratio = torch.tensor([1.5, 0.5, 1.1, 0.7])
    adv = torch.tensor([1.0, 1.0, -2.0, -1.0])
    # min(1.5, 1.2) = 1.2; min(0.5, 0.8) = 0.5; min(-2.2, -2.2) = -2.2; min(-0.7, -0.8) = -0.8
    assert float(clipped_surrogate(ratio, adv, 0.2)) == pytest.approx(-(1.2 + 0.5 - 2.2 - 0.8) / 4)


def test_gaussian_log_prob_matches_torch():
    mean, log_std = torch.tensor([[0.1, -0.2]]), torch.tensor([-0.5, 0.3])
    a = torch.tensor([[0.4, 0.0]])
    ref = torch.distributions.Normal(mean, log_std.exp()).log_prob(a).sum(-1)
    assert float(gaussian_log_prob(a, mean, log_std)) == pytest.approx(float(ref), abs=1e-6)
    assert float(gaussian_log_prob(mean, mean, torch.zeros(2))) == pytest.approx(
        -math.log(2 * math.pi))


def _fixed_batch(policy: CrowdAttnPolicy, n: int = 256) -> Batch:
    g = torch.Generator().manual_seed(0)
    robot = torch.randn(n, 9, generator=g)
    humans = torch.randn(n, 20, 12, generator=g)
    mask = torch.rand(n, 20, generator=g) < 0.5
    hidden = torch.zeros(n, policy.config.hidden_dim)
    with torch.no_grad():
        mean, log_std, _, _ = policy(robot, humans, mask, hidden)
        actions = mean + torch.randn(n, 2, generator=g) * log_std.exp()
        logp = gaussian_log_prob(actions, mean, log_std)
    return Batch(robot, humans, mask, hidden, actions, logp,
                 advantages=torch.randn(n, generator=g), returns=torch.randn(n, generator=g))


def test_one_update_lowers_the_loss_on_a_fixed_batch():
    torch.manual_seed(0)
    policy = CrowdAttnPolicy()
    cfg = PPOConfig(epochs=1, minibatch=256, lr=1e-3)
    batch = _fixed_batch(policy)
    before = float(ppo_loss(policy, batch, cfg)[0].detach())
    opt = torch.optim.Adam(policy.parameters(), lr=cfg.lr)
    ppo_update(policy, opt, batch, cfg, torch.Generator().manual_seed(1))
    after = float(ppo_loss(policy, batch, cfg)[0].detach())
    assert after < before - 1e-3
