"""People as a camera detector and tracker report them: field of view, noise, dropouts, id
switches.

The paper's field robot runs crowdattn-rl on "camera detection + tracking of pedestrians"
(REFERENCE §5), not on the simulator's true people. :class:`CameraConfig` describes such a
detector. Two models use it, so that what the policy is trained on and what the robot gets in
the sim field come from one rule (:func:`detect`):

* :func:`tracked_view` (training, batched, memoryless): each step, who is seen and where, with
  the tracker's velocity noisy and, for a track that just (re)started, unknown (zero);
* :class:`planners.agent.tracking.CameraTracker` (the agent's sim field): detections from
  :func:`detect` go through a real nearest-neighbour tracker, whose ids and finite-difference
  velocities carry over from frame to frame.

Frames and units: world frame, metres, seconds, radians counter-clockwise from +x. The camera
sits at the robot's centre and looks along its heading.

The field camera (:data:`FIELD_CAMERA`) is our assumption, not the paper's: the paper names no
camera. 90 deg is an RGB-D camera's horizontal field of view (about 87 deg), 8 m its useful
range for people; 5 cm of position noise, a 10 % chance to miss a visible person in a frame and
a 2 % chance per frame that a track restarts under a new id.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planners.errors import ConfigError

__all__ = ["FIELD_CAMERA", "CameraConfig", "detect", "in_view", "tracked_view"]


@dataclass(frozen=True)
class CameraConfig:
    """A people detector and tracker on the robot.

    Attributes
    ----------
    fov_deg : horizontal field of view, centred on the robot's heading (360: all round).
    range_m : people farther than this (centre distance) are not detected.
    noise_m : standard deviation of the Gaussian noise on each detected position, per axis.
    vel_noise_mps : standard deviation of the Gaussian noise on a tracked velocity, per axis
        (training model; the agent's tracker gets its own from the position noise).
    p_dropout : probability that a person in view is missed in one frame.
    p_id_switch : probability per frame that a person's track restarts under a new id (its
        velocity is unknown again).
    """

    fov_deg: float = 360.0
    range_m: float = math.inf
    noise_m: float = 0.0
    vel_noise_mps: float = 0.0
    p_dropout: float = 0.0
    p_id_switch: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 < self.fov_deg <= 360.0:
            raise ConfigError(f"CameraConfig.fov_deg must be in (0, 360], got {self.fov_deg}")
        if not self.range_m > 0:
            raise ConfigError(f"CameraConfig.range_m must be > 0, got {self.range_m}")
        for name in ("noise_m", "vel_noise_mps"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"CameraConfig.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("p_dropout", "p_id_switch"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"CameraConfig.{name} must be in [0, 1], "
                                  f"got {getattr(self, name)}")

    @property
    def perfect(self) -> bool:
        """True when the detector sees everyone, exactly (the simulator's people)."""
        return (self.fov_deg >= 360.0 and math.isinf(self.range_m) and self.noise_m == 0
                and self.vel_noise_mps == 0 and self.p_dropout == 0 and self.p_id_switch == 0)


FIELD_CAMERA = CameraConfig(fov_deg=90.0, range_m=8.0, noise_m=0.05, vel_noise_mps=0.1,
                            p_dropout=0.1, p_id_switch=0.02)
"""The sim field's camera and the field-drive training option (module docstring)."""


def in_view(rel_m: np.ndarray, heading_rad: np.ndarray, config: CameraConfig) -> np.ndarray:
    """Who is inside the field of view and range.

    Parameters
    ----------
    rel_m : (B, P, 2) people's positions relative to the robot, world axes, metres.
    heading_rad : (B,) robot headings.
    config : the camera.

    Returns
    -------
    (B, P) bool: centre distance <= ``range_m`` and bearing from the heading within
    ``fov_deg / 2`` (inclusive).
    """
    rel = np.asarray(rel_m, float)
    dist = np.hypot(rel[..., 0], rel[..., 1])
    ok = dist <= config.range_m
    if config.fov_deg >= 360.0:
        return ok
    bearing = np.arctan2(rel[..., 1], rel[..., 0]) - np.asarray(heading_rad, float)[:, None]
    off = np.abs((bearing + np.pi) % (2 * np.pi) - np.pi)
    return ok & (off <= math.radians(config.fov_deg) / 2 + 1e-12)


def detect(
    pos_m: np.ndarray,
    present: np.ndarray,
    robot_pos_m: np.ndarray,
    heading_rad: np.ndarray,
    *,
    config: CameraConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """One camera frame: who is detected, and where.

    Parameters
    ----------
    pos_m : (B, P, 2) true positions (world, metres).
    present : (B, P) bool, which slots hold a person.
    robot_pos_m : (B, 2) robot positions; heading_rad : (B,) its headings.
    config : the camera; rng : the noise source (draws a fixed number of values per call,
        ``B * P`` for the dropouts and ``2 * B * P`` for the noise).

    Returns
    -------
    detected : (B, P) bool, present, in view and not dropped.
    pos : (B, P, 2) detected positions (true + noise; undetected slots keep the true value).
    """
    pos = np.asarray(pos_m, float)
    rel = pos - np.asarray(robot_pos_m, float)[:, None, :]
    dropped = rng.random(present.shape) < config.p_dropout
    noise = rng.normal(0.0, 1.0, pos.shape) * config.noise_m
    detected = np.asarray(present, bool) & in_view(rel, heading_rad, config) & ~dropped
    return detected, np.where(detected[..., None], pos + noise, pos)


def tracked_view(
    pos_m: np.ndarray,
    vel_mps: np.ndarray,
    present: np.ndarray,
    robot_pos_m: np.ndarray,
    heading_rad: np.ndarray,
    *,
    config: CameraConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The people a tracker reports this step (the training model; memoryless).

    Detection is :func:`detect`. A detected person's velocity is the true one plus Gaussian
    ``vel_noise_mps`` noise, except that with probability ``p_id_switch`` its track has just
    (re)started: its velocity is unknown, reported as zero.

    Parameters and shapes as :func:`detect`, with ``vel_mps`` (B, P, 2) the true velocities.

    Returns
    -------
    pos (B, P, 2), vel (B, P, 2), seen (B, P) bool: the reported people (slots where ``seen``
    is False are to be ignored).
    """
    seen, pos = detect(pos_m, present, robot_pos_m, heading_rad, config=config, rng=rng)
    vel = np.asarray(vel_mps, float)
    fresh = rng.random(seen.shape) < config.p_id_switch
    noisy = vel + rng.normal(0.0, 1.0, vel.shape) * config.vel_noise_mps
    return pos, np.where(fresh[..., None], 0.0, noisy), seen
