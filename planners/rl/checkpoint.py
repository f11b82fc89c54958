"""crowdattn-rl checkpoints: what is saved, and loading a policy back.

A checkpoint is a ``torch.save`` dict readable with ``weights_only=True``:

- ``policy_state``, ``policy_config`` (dict of :class:`~planners.rl.policy.PolicyConfig`),
  ``env_config`` (nested dict of :class:`~planners.rl.env.TrainEnvConfig`);
- training state (absent from the slim copy in ``planners/checkpoints/``): ``optimizer_state``,
  ``env_steps``, ``update``, ``episode_counters``, ``generator_state`` (torch RNG of the action
  noise and minibatch order), ``wall_s``, ``train_config``;
- ``record``: free-form metadata (metrics, command), optional.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from planners.camera import CameraConfig
from planners.errors import DataFileError
from planners.rl.crowds import CrowdMixConfig
from planners.rl.env import TrainEnvConfig
from planners.rl.features import FeatureConfig
from planners.rl.policy import CrowdAttnPolicy, PolicyConfig
from planners.rl.reward import RewardConfig
from planners.rl.scenarios import ScenarioConfig
from planners.sim.orca import OrcaConfig

DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "crowdattn_rl.pt"
"""The committed, trained policy (package data)."""
FIELD_CHECKPOINT = DEFAULT_CHECKPOINT.with_name("crowdattn_rl_field.pt")
"""The committed field-drive policy (issue 23 item 6: differential drive 0.8 m/s, 45 deg/s,
people through the camera tracker); the agent runs crowdattn-rl with it on the robot."""


def env_config_to_dict(config: TrainEnvConfig) -> dict[str, Any]:
    return asdict(config)


def env_config_from_dict(d: dict[str, Any]) -> TrainEnvConfig:
    """Inverse of :func:`env_config_to_dict` (lists back to tuples)."""
    def tup(x: dict[str, Any]) -> dict[str, Any]:
        return {k: tuple(v) if isinstance(v, list) else v for k, v in x.items()}

    rest = {k: v for k, v in d.items()
            if k not in ("scenario", "features", "reward", "orca", "mix", "tracker")}
    mix, tracker = d.get("mix"), d.get("tracker")
    return TrainEnvConfig(
        scenario=ScenarioConfig(**tup(d["scenario"])), features=FeatureConfig(**d["features"]),
        reward=RewardConfig(**d["reward"]), orca=OrcaConfig(**d["orca"]),
        mix=None if mix is None else CrowdMixConfig(**tup(mix)),
        tracker=None if tracker is None else CameraConfig(**tracker), **rest,
    )


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The checkpoint dict at ``path``; a missing or foreign file raises DataFileError."""
    p = Path(path)
    if not p.is_file():
        raise DataFileError(p, "crowdattn-rl checkpoint not found (train one with "
                               "`crowdnav train rl`)")
    try:
        ckpt = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for a foreign file
        raise DataFileError(p, f"not a readable torch checkpoint ({exc})") from exc
    if not isinstance(ckpt, dict) or not {"policy_state", "policy_config", "env_config"} <= set(
        ckpt
    ):
        raise DataFileError(p, "expected a dict with policy_state, policy_config, env_config")
    return ckpt


def load_policy(path: str | Path) -> tuple[CrowdAttnPolicy, TrainEnvConfig, dict[str, Any]]:
    """``(policy in eval mode, its environment config, the checkpoint dict)`` from ``path``."""
    ckpt = read_checkpoint(path)
    policy = CrowdAttnPolicy(PolicyConfig(**ckpt["policy_config"]))
    policy.load_state_dict(ckpt["policy_state"])
    policy.eval()
    return policy, env_config_from_dict(ckpt["env_config"]), ckpt


def slim(ckpt: dict[str, Any], record: dict[str, Any] | None = None) -> dict[str, Any]:
    """The deployable part of a training checkpoint (policy + configs + ``record``)."""
    out = {k: ckpt[k] for k in ("policy_state", "policy_config", "env_config")}
    out["record"] = dict(record or ckpt.get("record") or {})
    return out
