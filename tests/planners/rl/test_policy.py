"""The crowdattn-rl network: shapes, action limits, masking."""

from __future__ import annotations

import numpy as np
import torch

from planners.rl.features import action_to_world
from planners.rl.policy import CrowdAttnPolicy


def _inputs(b: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(b, 9, generator=g) * 3, torch.randn(b, 20, 12, generator=g) * 10,
            torch.rand(b, 20, generator=g) < 0.6)


def test_output_shapes_and_mean_within_limits():
    torch.manual_seed(0)
    policy = CrowdAttnPolicy()
    robot, humans, mask = _inputs(64)
    mask[0] = False  # nobody around: must still be finite
    mean, log_std, value, hidden = policy(robot, humans, mask, policy.initial_state(64))
    assert mean.shape == (64, 2) and log_std.shape == (2,)
    assert value.shape == (64,) and hidden.shape == (64, 128)
    assert torch.isfinite(mean).all() and torch.isfinite(value).all()
    assert (mean.abs() <= 1).all()
    # any action, however large, ends at or below v_max after the conversion
    big = mean.detach().numpy() * 50
    world = action_to_world(big, np.tile([1.0, 0.0], (64, 1)), np.full(64, 1.75))
    assert (np.hypot(*world.T) <= 1.75 + 1e-9).all()


def test_masked_slots_do_not_change_the_output():
    torch.manual_seed(0)
    policy = CrowdAttnPolicy().eval()
    robot, humans, mask = _inputs(8)
    h0 = policy.initial_state(8)
    out = policy(robot, humans, mask, h0)[0]
    humans2 = humans.clone()
    humans2[~mask] = 123.0
    torch.testing.assert_close(policy(robot, humans2, mask, h0)[0], out)
    humans2[mask] += 1.0  # but a present person does
    assert not torch.allclose(policy(robot, humans2, mask, h0)[0], out)


def test_gru_state_carries_history():
    torch.manual_seed(0)
    policy = CrowdAttnPolicy().eval()
    robot, humans, mask = _inputs(4)
    _, _, _, h1 = policy(robot, humans, mask, policy.initial_state(4))
    a0 = policy(robot, humans, mask, policy.initial_state(4))[2]
    a1 = policy(robot, humans, mask, h1)[2]
    assert not torch.allclose(a0, a1)
