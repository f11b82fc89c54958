"""The crowdattn-rl network (after Liu et al., ICRA 2023), small enough to train on a CPU.

Inputs (:class:`~planners.rl.env.PolicyInput`): robot state ``(B, 9)``, people ``(B, H, D)``
(H = 20 nearest, D = 12: relative position now and at 5 constant-velocity predicted steps),
mask ``(B, H)`` and the GRU state ``(B, 128)``.

1. Embeddings: robot state -> MLP -> ``(B, E)``; each person -> MLP -> ``(B, H, E)``
   (E = 64; inputs scaled by fixed constants, positions by 1/5 m).
2. Human-human self-attention: 8-head multi-head attention over the present people (masked
   keys), residual + layer norm.
3. Robot-human attention: the robot embedding queries the attended people (1 head, masked);
   a robot with nobody around gets a zero context.
4. ``[robot embedding, context]`` -> GRU cell (128) -> the policy's Gaussian mean over
   ``(ax, ay)`` (goal frame, units of v_max; a tanh keeps the mean inside [-1, 1]^2) with a
   state-independent learned log standard deviation, and the value head.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from planners.errors import ConfigError
from planners.rl.features import ROBOT_STATE_DIM


@dataclass(frozen=True)
class PolicyConfig:
    """Network sizes (stored in every checkpoint)."""

    human_dim: int = 12
    embed_dim: int = 64
    heads: int = 8
    hidden_dim: int = 128
    init_log_std: float = -0.7
    pos_scale_m: float = 5.0

    def __post_init__(self) -> None:
        if self.embed_dim % self.heads:
            raise ConfigError("PolicyConfig.embed_dim must be a multiple of heads")
        if self.human_dim < 2 or self.human_dim % 2:
            raise ConfigError("PolicyConfig.human_dim must be an even number >= 2")

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def _mlp(n_in: int, n_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, n_out), nn.ReLU(), nn.Linear(n_out, n_out), nn.ReLU())


class CrowdAttnPolicy(nn.Module):
    """Actor-critic network (module docstring). ``forward`` returns
    ``(mean (B, 2), log_std (2,), value (B,), next hidden (B, hidden_dim))``."""

    def __init__(self, config: PolicyConfig = PolicyConfig()) -> None:
        super().__init__()
        self.config = config
        e = config.embed_dim
        self.robot_embed = _mlp(ROBOT_STATE_DIM, e)
        self.human_embed = _mlp(config.human_dim, e)
        self.self_attn = nn.MultiheadAttention(e, config.heads, batch_first=True)
        self.norm = nn.LayerNorm(e)
        self.cross_attn = nn.MultiheadAttention(e, 1, batch_first=True)
        self.gru = nn.GRUCell(2 * e, config.hidden_dim)
        actor_out = nn.Linear(64, 2)
        nn.init.orthogonal_(actor_out.weight, gain=0.01)  # start near the zero action
        nn.init.zeros_(actor_out.bias)
        self.actor = nn.Sequential(nn.Linear(config.hidden_dim, 64), nn.Tanh(), actor_out)
        self.critic = nn.Sequential(nn.Linear(config.hidden_dim, 64), nn.Tanh(), nn.Linear(64, 1))
        self.log_std = nn.Parameter(torch.full((2,), config.init_log_std))
        # robot state scaling: distance and speeds in units of pos_scale_m and 1 m/s
        scale = torch.ones(ROBOT_STATE_DIM)
        scale[0] = 1.0 / config.pos_scale_m
        self.robot_scale: torch.Tensor
        self.register_buffer("robot_scale", scale)

    def initial_state(self, batch: int) -> torch.Tensor:
        """(batch, hidden_dim) zeros: the GRU state at an episode's start."""
        return torch.zeros(batch, self.config.hidden_dim)

    def forward(
        self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor, hidden: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        r = self.robot_embed(robot * self.robot_scale)  # (B, E)
        h = self.human_embed(humans / self.config.pos_scale_m)  # (B, H, E)
        anyone = mask.any(dim=1)  # (B,)
        # an all-masked row would give NaN: let it attend to slot 0 and zero the result below
        key_pad = ~mask
        key_pad[:, 0] &= anyone
        att, _ = self.self_attn(h, h, h, key_padding_mask=key_pad, need_weights=False)
        h = self.norm(h + att)
        ctx, _ = self.cross_attn(r[:, None, :], h, h, key_padding_mask=key_pad,
                                 need_weights=False)
        ctx = ctx[:, 0] * anyone[:, None].to(ctx.dtype)
        nxt = self.gru(torch.cat([r, ctx], dim=-1), hidden)
        mean = torch.tanh(self.actor(nxt))
        value = self.critic(nxt)[:, 0]
        return mean, self.log_std, value, nxt


def as_tensors(
    robot: np.ndarray, humans: np.ndarray, mask: np.ndarray
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """numpy batch -> float32 / bool tensors (no copy where possible)."""
    return (torch.as_tensor(robot, dtype=torch.float32),
            torch.as_tensor(humans, dtype=torch.float32), torch.as_tensor(mask, dtype=torch.bool))
