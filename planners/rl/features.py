"""What the crowdattn-rl policy sees: the robot state and the 20 nearest people, batched.

Everything is expressed in the *goal frame* of each robot: origin at the robot, +x towards the
goal, +y 90 deg counter-clockwise from it. This makes the policy invariant to where the route
lies in the world. The policy's action ``a = (ax, ay)`` is a velocity in this frame in units of
``v_max`` (``|a| <= 1`` after clipping); :func:`action_to_world` turns it into m/s.

Robot state, 9 values per robot (:data:`ROBOT_STATE_FIELDS`):

====  ======================  =========================================================
col   name                    meaning
====  ======================  =========================================================
0     goal_dist_m             distance from the robot to its goal
1     vel_x_mps, 2 vel_y_mps  robot velocity in the goal frame
3     v_max_mps               the robot's speed limit
4     radius_m                the collision distance (robot-person centre distance)
5     cos_heading,            robot heading relative to the goal direction
6     sin_heading
7     unicycle                1.0 for a differential-drive robot, 0.0 for holonomic
8     omega_max_radps         yaw-rate limit (differential drive; as configured otherwise)
====  ======================  =========================================================

People, ``(B, n_humans, 2 + 2 * n_pred)`` per robot: the relative position of each of the
``n_humans`` nearest people now and at ``n_pred`` future times ``k * pred_dt_s`` predicted by
*constant velocity* (``p + k * pred_dt_s * v``), all relative to the robot's current position
in its goal frame, nearest first. People beyond ``sensor_range_m`` and missing slots are masked
(mask False, features zero).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planners.errors import ConfigError

ROBOT_STATE_FIELDS: tuple[str, ...] = (
    "goal_dist_m", "vel_x_mps", "vel_y_mps", "v_max_mps", "radius_m",
    "cos_heading", "sin_heading", "unicycle", "omega_max_radps",
)
ROBOT_STATE_DIM = len(ROBOT_STATE_FIELDS)


@dataclass(frozen=True)
class FeatureConfig:
    """How people are turned into policy inputs.

    Attributes
    ----------
    n_humans : people slots (the nearest ones).
    n_pred : predicted steps per person (constant velocity).
    pred_dt_s : time between predicted steps.
    sensor_range_m : people farther than this (centre distance) are masked out.
    """

    n_humans: int = 20
    n_pred: int = 5
    pred_dt_s: float = 0.25
    sensor_range_m: float = 10.0

    def __post_init__(self) -> None:
        if self.n_humans < 1 or self.n_pred < 0:
            raise ConfigError("FeatureConfig.n_humans must be >= 1 and n_pred >= 0")
        if not (self.pred_dt_s > 0 and self.sensor_range_m > 0):
            raise ConfigError("FeatureConfig.pred_dt_s and sensor_range_m must be > 0")

    @property
    def human_dim(self) -> int:
        """Values per person: (x, y) now and at each predicted step."""
        return 2 * (1 + self.n_pred)


def goal_frame(robot_pos_m: np.ndarray, goal_m: np.ndarray) -> np.ndarray:
    """(B, 2) unit vectors of the goal frame's +x axis (robot -> goal; +x world if at goal)."""
    delta = np.asarray(goal_m, float) - np.asarray(robot_pos_m, float)
    dist = np.hypot(delta[:, 0], delta[:, 1])
    ex = np.where(dist[:, None] > 1e-9, delta / np.maximum(dist, 1e-9)[:, None], [1.0, 0.0])
    return ex


def to_frame(vec: np.ndarray, ex: np.ndarray) -> np.ndarray:
    """World vectors ``(B, ..., 2)`` in the goal frames ``ex (B, 2)``, same shape."""
    shape = (ex.shape[0],) + (1,) * (vec.ndim - 2) + (2,)
    c, s = ex[:, 0].reshape(shape[:-1]), ex[:, 1].reshape(shape[:-1])
    x, y = vec[..., 0], vec[..., 1]
    return np.stack([c * x + s * y, -s * x + c * y], axis=-1)


def action_to_world(action: np.ndarray, ex: np.ndarray, v_max_mps: np.ndarray) -> np.ndarray:
    """Policy actions ``(B, 2)`` (goal frame, units of v_max) -> world velocities (B, 2) m/s.

    The action is first clipped to ``|a| <= 1``, so the speed never exceeds ``v_max_mps (B,)``.
    """
    a = np.asarray(action, float)
    norm = np.hypot(a[:, 0], a[:, 1])
    a = a * (1.0 / np.maximum(norm, 1.0))[:, None]
    c, s = ex[:, 0], ex[:, 1]
    world = np.stack([c * a[:, 0] - s * a[:, 1], s * a[:, 0] + c * a[:, 1]], axis=-1)
    return world * np.asarray(v_max_mps, float)[:, None]


def holonomic_to_unicycle(
    vel_mps: np.ndarray,
    heading_rad: np.ndarray,
    v_max_mps: np.ndarray | float,
    omega_max_radps: np.ndarray | float,
    dt_s: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Turn desired world velocities into differential-drive commands.

    With ``err`` the heading error towards ``vel_mps`` (wrapped to [-pi, pi)):
    ``omega = clip(err / dt_s, -omega_max, omega_max)`` and
    ``v = clip(|vel| * cos(err), 0, v_max)`` (no reversing; a desired velocity behind the robot
    gives a turn on the spot). A desired speed under 1e-6 m/s gives ``(0, 0)``.

    Parameters
    ----------
    vel_mps : (B, 2) desired world velocities.
    heading_rad : (B,) robot headings.
    v_max_mps, omega_max_radps : (B,) or scalars, limits.
    dt_s : control step.

    Returns
    -------
    v_mps (B,), omega_radps (B,)
    """
    vel = np.asarray(vel_mps, float)
    speed = np.hypot(vel[:, 0], vel[:, 1])
    err = np.arctan2(vel[:, 1], vel[:, 0]) - np.asarray(heading_rad, float)
    err = (err + np.pi) % (2 * np.pi) - np.pi
    moving = speed > 1e-6
    omega = np.where(moving, np.clip(err / dt_s, -omega_max_radps, omega_max_radps), 0.0)
    v = np.where(moving, np.clip(speed * np.cos(err), 0.0, v_max_mps), 0.0)
    return v, omega


def robot_state(
    robot_pos_m: np.ndarray,
    robot_vel_mps: np.ndarray,
    heading_rad: np.ndarray,
    goal_m: np.ndarray,
    *,
    v_max_mps: np.ndarray | float,
    radius_m: np.ndarray | float,
    unicycle: np.ndarray | bool,
    omega_max_radps: np.ndarray | float,
) -> tuple[np.ndarray, np.ndarray]:
    """The 9-value robot state (see the module docstring) and the goal frames.

    All inputs are batched over B robots: positions/velocities ``(B, 2)``, the rest ``(B,)``.
    Returns ``state (B, 9)`` float32 and ``ex (B, 2)`` (goal-frame +x axes, world).
    """
    pos = np.asarray(robot_pos_m, float)
    ex = goal_frame(pos, goal_m)
    dist = np.hypot(*(np.asarray(goal_m, float) - pos).T)
    vel = to_frame(np.asarray(robot_vel_mps, float), ex)
    rel_heading = np.asarray(heading_rad, float) - np.arctan2(ex[:, 1], ex[:, 0])
    state = np.stack(
        [
            dist, vel[:, 0], vel[:, 1],
            np.broadcast_to(v_max_mps, dist.shape), np.broadcast_to(radius_m, dist.shape),
            np.cos(rel_heading), np.sin(rel_heading),
            np.broadcast_to(unicycle, dist.shape).astype(float),
            np.broadcast_to(omega_max_radps, dist.shape),
        ],
        axis=-1,
    )
    return state.astype(np.float32), ex


def predict_constant_velocity(
    ped_pos_m: np.ndarray, ped_vel_mps: np.ndarray, n_pred: int, pred_dt_s: float
) -> np.ndarray:
    """Positions now and at ``k * pred_dt_s``, ``k = 1..n_pred``: ``(..., P, 1 + n_pred, 2)``."""
    k = np.arange(n_pred + 1, dtype=float) * pred_dt_s
    return ped_pos_m[..., None, :] + k[:, None] * ped_vel_mps[..., None, :]


def human_features(
    robot_pos_m: np.ndarray,
    ex: np.ndarray,
    traj_m: np.ndarray,
    present: np.ndarray,
    config: FeatureConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """The ``n_humans`` nearest people's relative positions now and predicted.

    Parameters
    ----------
    robot_pos_m : (B, 2) robot positions.
    ex : (B, 2) goal-frame axes (:func:`goal_frame`).
    traj_m : (B, P, 1 + n_pred, 2) people's world positions now and predicted
        (:func:`predict_constant_velocity`); any P.
    present : (B, P) bool, which slots hold a person.
    config : feature settings.

    Returns
    -------
    feats : (B, n_humans, 2 * (1 + n_pred)) float32, nearest first, zero where masked.
    mask : (B, n_humans) bool, True where a person is there (and within sensor range).
    """
    B, P = present.shape
    n = config.n_humans
    rel = traj_m - np.asarray(robot_pos_m, float)[:, None, None, :]
    dist = np.hypot(rel[:, :, 0, 0], rel[:, :, 0, 1])
    valid = present & (dist <= config.sensor_range_m)
    key = np.where(valid, dist, np.inf)
    if n < P:
        idx = np.argpartition(key, n - 1, axis=1)[:, :n]
        idx = np.take_along_axis(idx, np.argsort(np.take_along_axis(key, idx, 1), 1), 1)
    else:
        idx = np.argsort(key, axis=1)
    rows = np.arange(B)[:, None]
    sel = to_frame(rel[rows, idx].reshape(B, -1, 2), ex).reshape(B, idx.shape[1], config.human_dim)
    mask = valid[rows, idx]
    feats = np.zeros((B, n, config.human_dim), dtype=np.float32)
    feats[:, : idx.shape[1]] = np.where(mask[..., None], sel, 0.0)
    full_mask = np.zeros((B, n), dtype=bool)
    full_mask[:, : idx.shape[1]] = mask
    return feats, full_mask
