"""PPO (clipped surrogate, GAE) for the recurrent crowdattn-rl policy, written here.

Why not stable-baselines3 / sb3-contrib: SB3's PPO has no recurrent policies and
sb3-contrib's RecurrentPPO is built around an LSTM state (a ``(h, c)`` pair in its rollout
buffer and policy classes); the GRU and the attention encoder of this policy would have to be
forced through those. The algorithm is short, so it lives here with tests of its parts.

Recurrence: each rollout sample stores the GRU state the policy had *before* that step; an
update re-runs the network one step from that stored state (truncated back-propagation of
length one). Episode starts reset the state to zeros. A time-out is treated as an episode end
(no bootstrap from the cut-off state), a small bias for episodes that long.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from planners.errors import ConfigError
from planners.rl.policy import CrowdAttnPolicy


@dataclass(frozen=True)
class PPOConfig:
    """PPO settings. REFERENCE gives lr 4e-5, gamma 0.99, GAE 0.95, clip 0.2; we train with
    lr 3e-4 (the rate most PPO set-ups use) because the CPU budget here is ~10^6-10^7 steps, a
    tenth of the paper's, and 4e-5 barely moves in that time."""

    lr: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2
    epochs: int = 4
    minibatch: int = 512
    value_coef: float = 0.5
    entropy_coef: float = 0.0
    max_grad_norm: float = 0.5
    reward_scale: float = 0.1

    def __post_init__(self) -> None:
        if not (self.lr > 0 and 0 < self.gamma <= 1 and 0 <= self.gae_lambda <= 1):
            raise ConfigError("PPOConfig needs lr > 0, 0 < gamma <= 1, 0 <= gae_lambda <= 1")
        if not (self.clip > 0 and self.epochs >= 1 and self.minibatch >= 1):
            raise ConfigError("PPOConfig needs clip > 0, epochs >= 1, minibatch >= 1")


def compute_gae(
    rewards: np.ndarray, values: np.ndarray, dones: np.ndarray, last_value: np.ndarray,
    *, gamma: float, lam: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Generalised advantage estimates over a rollout of T steps for B environments.

    ``delta_t = r_t + gamma * V_{t+1} * (1 - done_t) - V_t`` and
    ``A_t = delta_t + gamma * lam * (1 - done_t) * A_{t+1}``, where ``done_t`` means the episode
    ended with action ``t`` (so ``V_{t+1}`` belongs to the next episode and is not used) and
    ``V_T = last_value``.

    Parameters
    ----------
    rewards, values, dones : (T, B).
    last_value : (B,) value of the state after the last step.

    Returns
    -------
    advantages (T, B), returns (T, B) = advantages + values.
    """
    T = rewards.shape[0]
    adv = np.zeros_like(rewards, dtype=np.float64)
    running = np.zeros(rewards.shape[1])
    next_value = np.asarray(last_value, np.float64)
    for t in range(T - 1, -1, -1):
        keep = 1.0 - dones[t].astype(np.float64)
        delta = rewards[t] + gamma * next_value * keep - values[t]
        running = delta + gamma * lam * keep * running
        adv[t] = running
        next_value = values[t]
    return adv, adv + values


def gaussian_log_prob(actions: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor
                      ) -> torch.Tensor:
    """Log density of ``actions (N, 2)`` under independent normals, summed: ``(N,)``."""
    z = (actions - mean) * torch.exp(-log_std)
    return (-0.5 * z**2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)


def clipped_surrogate(ratio: torch.Tensor, advantages: torch.Tensor, clip: float
                      ) -> torch.Tensor:
    """PPO's policy loss ``-mean(min(ratio * A, clip(ratio, 1-eps, 1+eps) * A))``."""
    unclipped = ratio * advantages
    clipped = torch.clamp(ratio, 1.0 - clip, 1.0 + clip) * advantages
    return -torch.min(unclipped, clipped).mean()


@dataclass(frozen=True, eq=False)
class Batch:
    """Rollout samples, flattened over (T, B): ``robot (N, 9)``, ``humans (N, H, D)``,
    ``mask (N, H)``, ``hidden (N, hidden_dim)``, ``actions (N, 2)``, ``log_prob (N,)``,
    ``advantages (N,)``, ``returns (N,)`` (torch tensors)."""

    robot: torch.Tensor
    humans: torch.Tensor
    mask: torch.Tensor
    hidden: torch.Tensor
    actions: torch.Tensor
    log_prob: torch.Tensor
    advantages: torch.Tensor
    returns: torch.Tensor

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    def take(self, idx: torch.Tensor) -> Batch:
        return Batch(*(getattr(self, f)[idx] for f in (
            "robot", "humans", "mask", "hidden", "actions", "log_prob", "advantages", "returns")))


def ppo_loss(policy: CrowdAttnPolicy, batch: Batch, config: PPOConfig
             ) -> tuple[torch.Tensor, dict[str, float]]:
    """Total PPO loss on ``batch`` (advantages normalised within it) and its parts."""
    mean, log_std, value, _ = policy(batch.robot, batch.humans, batch.mask, batch.hidden)
    logp = gaussian_log_prob(batch.actions, mean, log_std)
    ratio = torch.exp(logp - batch.log_prob)
    adv = batch.advantages
    if len(batch) > 1:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    policy_loss = clipped_surrogate(ratio, adv, config.clip)
    value_loss = 0.5 * ((batch.returns - value) ** 2).mean()
    entropy = (log_std + 0.5 * math.log(2 * math.pi * math.e)).sum()
    loss = policy_loss + config.value_coef * value_loss - config.entropy_coef * entropy
    with torch.no_grad():
        clip_frac = ((ratio - 1).abs() > config.clip).float().mean()
    return loss, {
        "policy_loss": float(policy_loss.detach()), "value_loss": float(value_loss.detach()),
        "entropy": float(entropy.detach()), "clip_frac": float(clip_frac),
    }


def ppo_update(
    policy: CrowdAttnPolicy, optimizer: torch.optim.Optimizer, batch: Batch,
    config: PPOConfig, generator: torch.Generator,
) -> dict[str, float]:
    """``config.epochs`` passes over ``batch`` in shuffled minibatches; mean stats of the
    last epoch."""
    n = len(batch)
    stats: dict[str, list[float]] = {}
    for _ in range(config.epochs):
        stats = {}
        perm = torch.randperm(n, generator=generator)
        for lo in range(0, n, config.minibatch):
            loss, parts = ppo_loss(policy, batch.take(perm[lo:lo + config.minibatch]), config)
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), config.max_grad_norm)
            optimizer.step()
            for k, v in parts.items():
                stats.setdefault(k, []).append(v)
    return {k: float(np.mean(v)) for k, v in stats.items()}
