"""Sampling MPC: a fixed fan of rollouts scored against predicted group spaces.

Rollouts (REFERENCE §1.6)
-------------------------
*Holonomic* (simulation, ``v_max`` 1.75 m/s, horizon K = 8 steps of 0.1 s): 12 headings
``linspace(-180, 180, 12)`` degrees measured counter-clockwise from the world +y axis (so
11 distinct directions: -180 and 180 coincide; we keep both to match the paper's count) x
3 speeds ``{1, 2/3, 1/3} v_max`` x 3 shapes ``{straight, left arc, right arc}`` + standing
still = 109 rollouts. An arc keeps its speed and lies exactly on a circle (left =
counter-clockwise). ``arc_turn="shared-radius"`` (default, the paper's code): every speed turns
on the same radius ``R = v_max dt (K - 1) / (pi / 2)``, so over the K steps the full-speed arc
turns ``(pi/2) K / (K - 1)`` (102.9 deg for K = 8), the 2/3 and 1/3 speed arcs 68.6 and 34.3
deg. ``arc_turn="quarter-turn"`` (our earlier fan): every arc turns by 90 deg over the horizon
(rate ``(pi/2) / (K dt)`` at every speed). The command executed is the velocity of the first
step, ``p_1 / dt`` (for an arc the chord of its first 0.1 s), so that executing it lands the
robot on the rollout's first point.

*Unicycle* (the real robot: 0.8 m/s, 45 deg/s): 9 forward speeds ``linspace(0, v_max, 10)[1:]``
x 9 yaw rates ``linspace(-omega_max, omega_max, 9)`` held over the horizon (exact arcs from the
current heading) + stop = 82 rollouts; the command is ``(v, omega)``. With ``turn_in_place``
(our default; ``False`` is the paper's fan) 8 more: each non-zero yaw rate at speed 0, so 90.
The paper's fan has no way to turn without driving: with the goal behind the robot every
forward arc ends farther from it than standing still does, so the robot stops and never moves
again (a field run ends ``stuck``). A turn in place keeps the robot's position, so it costs
exactly what stopping costs; among the cheapest rollouts of a unicycle fan the one whose heading
at the horizon's end points nearest the goal is taken (:meth:`UnicycleFan.pick`), which is
stopping whenever the robot already faces the goal: every choice that is not such a tie is the
paper's.

Cost (REFERENCE §1.6, paper eq. 1-4)
------------------------------------
``J = 0.65 * sum_{k=1..K} 0.9^(k-1) exp(-D_k) + 0.35 * ||goal - p_last_free||`` (the first
rollout point weighted 0.9^0 = 1, as the paper's code does), where ``p_k`` is the robot position
after ``k`` steps, ``D_k`` the signed distance (negative inside) from
``p_k`` to the nearest shape predicted for step ``k``, and ``p_last_free`` the last rollout
point before the first point that is inside a shape; when the first point is already inside,
``p_last_free`` is the robot's current position (so that entering a space buys no progress).
With no shapes the collision term is 0. Ties go to the lowest rollout index (the unicycle
fan: to the heading nearest the goal, above).

Pedestrian rule (the paper's ped-* and lidar-* baselines, REFERENCE §1.7): given the centre
of every shape (``centres_m``), ``D_k`` is the distance from ``p_k`` to the nearest centre and
the shapes (eggs) are only a hit test: from the first step whose point lies inside any egg on,
``D_k`` is negated for that step and every later one (:func:`proximity_distances`). The hit test
is the paper's code's (default, :class:`EggCentres`): a point is inside when its distance to the
*nearest* pedestrian's centre is at most that pedestrian's analytic egg radius
(:func:`planners.geometry.egg.personal_space`) in the point's direction. Given plain centres
(an array) instead, the test is our earlier one: inside any of the 20-point egg polygons
(a point inside a farther pedestrian's elongated egg counts as a hit too; a point between a
polygon's edge and the curved boundary does not).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal, NamedTuple, Protocol

import numpy as np

from planners.errors import ConfigError
from planners.geometry.egg import personal_space
from planners.geometry.polygon import nearest_signed_distance
from planners.types import Action, HolonomicAction, Kinematics, Observation, UnicycleAction

ArcTurn = Literal["shared-radius", "quarter-turn"]
ARC_TURNS: tuple[ArcTurn, ...] = ("shared-radius", "quarter-turn")
"""How the holonomic arcs turn (see the module docstring)."""


@dataclass(frozen=True)
class MpcConfig:
    """Options of the sampling MPC, with the paper's defaults.

    Attributes
    ----------
    kinematics : ``holonomic`` (109 rollouts) or ``unicycle`` (82).
    v_max_mps : top speed (1.75 simulation, 0.8 real robot).
    omega_max_radps : top yaw rate of the unicycle (pi/4).
    horizon : rollout length K in steps (8).
    dt_s : step (0.1 s).
    collision_weight : weight of the group-proximity term (0.65).
    goal_weight : weight of the distance-to-goal term (0.35).
    discount : gamma of the proximity term (0.9).
    n_headings : holonomic headings over [-180, 180] deg (12).
    speed_fractions : holonomic speeds as fractions of v_max.
    arc_turn : holonomic arcs: ``shared-radius`` (one radius for every speed, the paper's) or
        ``quarter-turn`` (every arc turns 90 deg over the horizon).
    clearance_m : first-step safety filter (guarded edge-MPC): the least centre distance the
        robot's next position keeps from the forecast people (0.6 m: the 0.5 m collision
        distance and a margin); 0 turns it off.
    n_linear, n_angular : unicycle speed and yaw-rate samples (9 x 9).
    turn_in_place : unicycle: also each non-zero yaw rate at speed 0 (90 rollouts); ``False``
        is the paper's fan (82), which cannot turn round to a goal behind it.
    """

    kinematics: Kinematics = "holonomic"
    v_max_mps: float = 1.75
    omega_max_radps: float = math.pi / 4
    horizon: int = 8
    dt_s: float = 0.1
    collision_weight: float = 0.65
    goal_weight: float = 0.35
    discount: float = 0.9
    n_headings: int = 12
    speed_fractions: tuple[float, ...] = (1.0, 2.0 / 3.0, 1.0 / 3.0)
    arc_turn: ArcTurn = "shared-radius"
    clearance_m: float = 0.6
    n_linear: int = 9
    n_angular: int = 9
    turn_in_place: bool = True

    def __post_init__(self) -> None:
        if self.kinematics not in ("holonomic", "unicycle"):
            raise ConfigError(f"kinematics must be holonomic or unicycle, not {self.kinematics!r}")
        if self.v_max_mps <= 0 or self.omega_max_radps <= 0:
            raise ConfigError("v_max_mps and omega_max_radps must be positive")
        if self.horizon < 1 or self.dt_s <= 0:
            raise ConfigError(f"need horizon >= 1 and dt_s > 0, got {self.horizon}, {self.dt_s}")
        if min(self.collision_weight, self.goal_weight) < 0 or not 0 < self.discount <= 1:
            raise ConfigError("weights must be >= 0 and discount in (0, 1]")
        if self.n_headings < 1 or self.n_linear < 1 or self.n_angular < 1:
            raise ConfigError("rollout sample counts must be >= 1")
        if not self.speed_fractions or not all(0 < f <= 1 for f in self.speed_fractions):
            raise ConfigError("speed_fractions must be in (0, 1]")
        if self.clearance_m < 0:
            raise ConfigError(f"clearance_m must be >= 0, got {self.clearance_m}")
        if self.arc_turn not in ARC_TURNS:
            raise ConfigError(f"arc_turn must be one of {', '.join(ARC_TURNS)}, not "
                              f"{self.arc_turn!r}")


class Rollouts(NamedTuple):
    """A rollout fan relative to the robot.

    Attributes
    ----------
    offsets_m : (R, K, 2) positions after steps 1..K minus the current position (world axes).
    commands : (R, 2) the command of each rollout: first-step world velocity ``(vx, vy)``
        (holonomic) or ``(v, omega)`` (unicycle).
    """

    offsets_m: np.ndarray
    commands: np.ndarray


def _arc_offsets(
    speed: np.ndarray, heading0: np.ndarray, omega: np.ndarray, times: np.ndarray
) -> np.ndarray:
    """Exact constant-speed, constant-turn-rate positions.

    speed, heading0, omega : (R,) each (heading counter-clockwise from +x).
    times : (K,) seconds. Returns (R, K, 2).
    """
    th = heading0[:, None] + omega[:, None] * times[None, :]
    straight = np.abs(omega) < 1e-12
    w = np.where(straight, 1.0, omega)[:, None]
    c0 = np.cos(heading0)[:, None]
    s0 = np.sin(heading0)[:, None]
    arc_x = speed[:, None] / w * (np.sin(th) - s0)
    arc_y = speed[:, None] / w * (c0 - np.cos(th))
    lin_x = speed[:, None] * times[None, :] * c0
    lin_y = speed[:, None] * times[None, :] * s0
    x = np.where(straight[:, None], lin_x, arc_x)
    y = np.where(straight[:, None], lin_y, arc_y)
    return np.stack([x, y], axis=-1)


def holonomic_fan(
    v_max_mps: float = 1.75,
    horizon: int = 8,
    dt_s: float = 0.1,
    *,
    n_headings: int = 12,
    speed_fractions: tuple[float, ...] = (1.0, 2.0 / 3.0, 1.0 / 3.0),
    arc_turn: ArcTurn = "shared-radius",
) -> Rollouts:
    """The holonomic fan: headings x speeds x {straight, left arc, right arc} + standing still.

    Order: heading-major, then speed, then shape (straight, left, right); standing still last.
    ``arc_turn``: one turning radius ``v_max dt (K - 1) / (pi / 2)`` for every speed (the
    paper's), or ``quarter-turn`` (every arc turns 90 deg over the horizon).

    Returns
    -------
    :class:`Rollouts` with ``offsets_m`` (12 * 3 * 3 + 1 = 109, K, 2) and first-step
    velocities ``commands`` (109, 2) in m/s.
    """
    phi = np.deg2rad(np.linspace(-180.0, 180.0, n_headings))  # from +y, counter-clockwise
    heading = phi + np.pi / 2  # from +x
    speeds = v_max_mps * np.asarray(speed_fractions, float)
    h, s, side = np.meshgrid(heading, speeds, np.array([0.0, 1.0, -1.0]), indexing="ij")
    if arc_turn == "shared-radius":
        radius = v_max_mps * dt_s * max(horizon - 1, 1) / (np.pi / 2)
        w = side * s / radius  # yaw rate of a speed on that radius
    else:
        w = side * (np.pi / 2) / (horizon * dt_s)
    times = dt_s * np.arange(1, horizon + 1, dtype=float)
    moving = _arc_offsets(s.ravel(), h.ravel(), w.ravel(), times)
    offsets = np.concatenate([moving, np.zeros((1, horizon, 2))])
    return Rollouts(offsets, offsets[:, 0, :] / dt_s)


def unicycle_fan(
    v_max_mps: float = 0.8,
    omega_max_radps: float = math.pi / 4,
    horizon: int = 8,
    dt_s: float = 0.1,
    heading_rad: float = 0.0,
    *,
    n_linear: int = 9,
    n_angular: int = 9,
    turn_in_place: bool = False,
) -> Rollouts:
    """The differential-drive fan: speeds x yaw rates held over the horizon, (turns in place,)
    stop.

    Order: speed-major, then yaw rate; with ``turn_in_place`` the non-zero yaw rates at speed
    0 (ascending); stop last.

    Returns
    -------
    :class:`Rollouts` with ``offsets_m`` (R, K, 2) from heading ``heading_rad`` (counter-
    clockwise from +x) and ``commands`` (R, 2) = ``(v_mps, omega_radps)``; R = 9 * 9 + 1 = 82
    (the paper's), 90 with ``turn_in_place`` (a turn in place stays at the start: zero offsets).
    """
    v = np.linspace(0.0, v_max_mps, n_linear + 1)[1:]
    om = np.linspace(-omega_max_radps, omega_max_radps, n_angular)
    vv, ww = np.meshgrid(v, om, indexing="ij")
    times = dt_s * np.arange(1, horizon + 1, dtype=float)
    head = np.full(vv.size, float(heading_rad))
    moving = _arc_offsets(vv.ravel(), head, ww.ravel(), times)
    turns = om[np.abs(om) > 1e-12] if turn_in_place else np.zeros(0)
    offsets = np.concatenate([moving, np.zeros((turns.size + 1, horizon, 2))])
    commands = np.concatenate([np.stack([vv.ravel(), ww.ravel()], axis=1),
                               np.stack([np.zeros_like(turns), turns], axis=1), np.zeros((1, 2))])
    return Rollouts(offsets, commands)


def holonomic_rollouts(
    v_max_mps: float = 1.75, horizon: int = 8, dt_s: float = 0.1
) -> np.ndarray:
    """(109, horizon, 2) holonomic rollout positions relative to the robot, metres.

    The positions of :func:`holonomic_fan` (same order); use the fan for the commands.
    """
    return holonomic_fan(v_max_mps, horizon, dt_s).offsets_m


def unicycle_rollouts(
    v_max_mps: float = 0.8,
    omega_max_radps: float = math.pi / 4,
    horizon: int = 8,
    dt_s: float = 0.1,
    heading_rad: float = 0.0,
) -> np.ndarray:
    """(82, horizon, 2) differential-drive rollout positions relative to the robot, metres.

    The positions of :func:`unicycle_fan` (same order); use the fan for the commands.
    """
    return unicycle_fan(v_max_mps, omega_max_radps, horizon, dt_s, heading_rad).offsets_m


def discount_weights(discount: float, horizon: int) -> np.ndarray:
    """(horizon,) weights of the proximity term: ``discount ** k`` for k = 0..K-1, so the first
    rollout point (the robot after one step) is weighted 1, as in the paper's code."""
    return discount ** np.arange(horizon, dtype=float)


def nearest_centre_distance(points_m: np.ndarray, centres_m: np.ndarray) -> np.ndarray:
    """(R, K, 2) rollout points, (K, S, 2) centres per step -> (R, K) distance to the nearest
    centre of the same step (m); S >= 1."""
    pts = np.asarray(points_m, float)
    cen = np.asarray(centres_m, float)
    K, S = cen.shape[:2]
    if pts.shape[0] * S <= 20_000:  # brute force over a few dozen pedestrians
        diff = pts[:, :, None, :] - cen[None]
        return np.sqrt(np.min(np.einsum("rksi,rksi->rks", diff, diff), axis=2))
    from scipy.spatial import cKDTree  # hundreds of scan points

    return np.stack([cKDTree(cen[k]).query(pts[:, k])[0] for k in range(K)], axis=1)


class EggCentres(NamedTuple):
    """The pedestrians of the paper's pedestrian rule, for its hit test (the nearest one's
    analytic egg, :func:`nearest_egg_hits`).

    Attributes
    ----------
    pos_m : (K, S, 2) each pedestrian's (forecast) centre at steps 1..K.
    vel_mps : (S, 2) or (K, S, 2) the velocity that shapes each egg.
    size_const : the egg's size constant (0.35; UNIV 0.25).
    offset_m : the egg's shrink (0.5 m for scan points, else 0).
    """

    pos_m: np.ndarray
    vel_mps: np.ndarray
    size_const: float = 0.35
    offset_m: float = 0.0


Centres = np.ndarray | EggCentres
"""What selects the pedestrian rule: plain (K, S, 2) centres (hit test: any egg polygon) or
:class:`EggCentres` (hit test: the nearest pedestrian's analytic egg, the paper's code)."""


def nearest_egg_hits(points_m: np.ndarray, centres: EggCentres) -> tuple[np.ndarray, np.ndarray]:
    """(R, K, 2) rollout points -> ((R, K) distance to the nearest centre of the same step,
    (R, K) whether the point lies inside (``<=``) that pedestrian's analytic egg).

    The paper's code's test: only the nearest pedestrian's egg is asked, at the angle of the
    point from that pedestrian's heading (a standing pedestrian heads along +x)."""
    pts = np.asarray(points_m, float)
    cen = np.asarray(centres.pos_m, float)  # (K, S, 2)
    R, K = pts.shape[:2]
    vel = np.broadcast_to(np.asarray(centres.vel_mps, float), cen.shape)
    diff = pts[:, :, None, :] - cen[None]  # (R, K, S, 2)
    dist2 = np.einsum("rksi,rksi->rks", diff, diff)
    j = np.argmin(dist2, axis=2)  # (R, K)
    kk = np.broadcast_to(np.arange(K)[None, :], (R, K))
    rel = diff[np.arange(R)[:, None], kk, j]  # (R, K, 2)
    v = vel[kk, j]  # (R, K, 2)
    dc = np.sqrt(dist2[np.arange(R)[:, None], kk, j])
    theta = np.arctan2(rel[..., 1], rel[..., 0]) - np.arctan2(v[..., 1], v[..., 0])
    radius = personal_space(theta, np.hypot(v[..., 0], v[..., 1]), centres.size_const,
                            centres.offset_m)
    return dc, dc <= radius


def proximity_distances(
    points_m: np.ndarray, shapes: np.ndarray, centres_m: Centres | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """``D_k`` of every rollout point and where it counts as inside: two (R, K) arrays.

    Without ``centres_m``: the signed distance to the nearest shape of step k (the group
    methods). With ``centres_m``, one centre per shape (the paper's pedestrian methods): the
    distance to the nearest centre, the eggs only a hit test: from the first step whose point
    is inside an egg on, every later step of the rollout is negated too. The hit test: with
    :class:`EggCentres` the nearest pedestrian's analytic egg (the paper's code); with a plain
    (K, S, 2) array of centres any of the egg polygons ``shapes``.
    """
    if isinstance(centres_m, EggCentres):
        if centres_m.pos_m.shape[1] == 0:
            d = np.full(np.asarray(points_m).shape[:2], np.inf)
            return d, np.zeros(d.shape, dtype=bool)
        dc, inside = nearest_egg_hits(points_m, centres_m)
        hit = np.logical_or.accumulate(inside, axis=1)
        return np.where(hit, -dc, dc), hit
    d = nearest_signed_distance(points_m, shapes)
    if centres_m is None:
        return d, d < 0.0
    hit = np.logical_or.accumulate(d < 0.0, axis=1)
    dc = nearest_centre_distance(points_m, centres_m)
    return np.where(hit, -dc, dc), hit


def rollout_costs(
    rollouts_world: np.ndarray,
    shapes: np.ndarray,
    goal: np.ndarray,
    config: MpcConfig,
    *,
    start_m: np.ndarray | None = None,
    centres_m: Centres | None = None,
) -> np.ndarray:
    """The MPC cost of every rollout (see the module docstring).

    Parameters
    ----------
    rollouts_world : (R, K, 2) rollout positions after steps 1..K, world frame (m).
    shapes : (K, S, V, 2) predicted shapes per step (padded polygons, world frame); S may be 0.
    goal : (2,) goal position (m).
    config : weights and discount.
    start_m : (2,) robot position now, the ``p_last_free`` of a rollout whose first point is
        inside a shape; when omitted, that rollout's first point is used instead.
    centres_m : the pedestrians for the paper's pedestrian rule (:func:`proximity_distances`):
        :class:`EggCentres` or (K, S, 2) centres of the shapes; None: signed distance to the
        shapes.

    Returns
    -------
    (R,) costs.
    """
    pts = np.asarray(rollouts_world, float)
    R, K = pts.shape[:2]
    shp = np.asarray(shapes, float)
    goal = np.asarray(goal, float)
    if shp.shape[1] == 0:
        collision = np.zeros(R)
        last_free = pts[:, -1]
    else:
        d, inside = proximity_distances(pts, shp, centres_m)  # (R, K) each
        collision = np.exp(-d) @ discount_weights(config.discount, K)
        entered = inside.any(axis=1)
        first_in = np.argmax(inside, axis=1)  # first inside step (0 if none)
        last_idx = np.where(entered, first_in - 1, K - 1)
        last_free = pts[np.arange(R), np.maximum(last_idx, 0)]
        start = pts[:, 0] if start_m is None else np.broadcast_to(np.asarray(start_m, float), (2,))
        last_free = np.where((last_idx < 0)[:, None], start, last_free)
    goal_term = np.linalg.norm(goal[None, :] - last_free, axis=1)
    return config.collision_weight * collision + config.goal_weight * goal_term


@dataclass(frozen=True)
class RobotState:
    """Where the robot is: ``pos_m`` (2,), ``heading_rad`` (from +x; unicycle rollouts)."""

    pos_m: np.ndarray
    heading_rad: float = 0.0

    @classmethod
    def from_observation(cls, obs: Observation) -> RobotState:
        return cls(np.asarray(obs.robot_pos_m, float), float(obs.robot_heading_rad))


class RolloutFan(Protocol):
    """A rollout fan with its kinematics resolved: ``rollouts`` (relative to the robot),
    ``world(robot) -> (R, K, 2)`` positions from the robot's pose (m), ``action(index)`` the
    command that starts rollout ``index``, ``pick(costs, robot, goal)`` the index of the
    rollout to take (:func:`cheapest`, or the unicycle's tie rule)."""

    @property
    def rollouts(self) -> Rollouts: ...

    def world(self, robot: RobotState) -> np.ndarray: ...

    def action(self, index: int) -> Action: ...

    def pick(self, costs: np.ndarray, robot: RobotState, goal: np.ndarray) -> int: ...


def cheapest(costs: np.ndarray) -> int:
    """The index of the least cost (R,); ties to the lowest index."""
    return int(np.argmin(costs))


@dataclass(frozen=True, eq=False)
class HolonomicFan:
    """The holonomic fan (:func:`holonomic_fan`): world-frame offsets, velocity commands."""

    rollouts: Rollouts

    @classmethod
    def from_config(cls, c: MpcConfig) -> HolonomicFan:
        return cls(holonomic_fan(c.v_max_mps, c.horizon, c.dt_s, n_headings=c.n_headings,
                                 speed_fractions=c.speed_fractions, arc_turn=c.arc_turn))

    def world(self, robot: RobotState) -> np.ndarray:
        return np.asarray(robot.pos_m, float)[None, None, :] + self.rollouts.offsets_m

    def action(self, index: int) -> Action:
        vx, vy = self.rollouts.commands[index]
        return HolonomicAction(vx, vy)

    def pick(self, costs: np.ndarray, robot: RobotState, goal: np.ndarray) -> int:
        return cheapest(costs)


@dataclass(frozen=True, eq=False)
class UnicycleFan:
    """The differential-drive fan (:func:`unicycle_fan`), built in the robot frame at heading 0
    and rotated to the robot's heading at each call; commands ``(v, omega)``."""

    rollouts: Rollouts

    horizon_s: float = 0.8

    @classmethod
    def from_config(cls, c: MpcConfig) -> UnicycleFan:
        return cls(unicycle_fan(c.v_max_mps, c.omega_max_radps, c.horizon, c.dt_s, 0.0,
                                n_linear=c.n_linear, n_angular=c.n_angular,
                                turn_in_place=c.turn_in_place), c.horizon * c.dt_s)

    def pick(self, costs: np.ndarray, robot: RobotState, goal: np.ndarray) -> int:
        """The cheapest rollout; among equally cheap ones (stopping and turning in place
        cost the same) the one whose heading after ``horizon_s`` points nearest the goal, then
        the lowest index.

        costs : (R,); goal : (2,) m. Returns an index into the fan."""
        first = cheapest(costs)
        best = float(costs[first])
        if not math.isfinite(best):
            return first
        tied = np.flatnonzero(costs <= best + 1e-12 * max(1.0, abs(best)))
        if tied.size == 1:
            return first
        to_goal = math.atan2(goal[1] - robot.pos_m[1], goal[0] - robot.pos_m[0])
        heading = robot.heading_rad + self.rollouts.commands[tied, 1] * self.horizon_s
        error = np.abs(np.angle(np.exp(1j * (to_goal - heading))))
        return int(tied[int(np.argmin(error))])

    def world(self, robot: RobotState) -> np.ndarray:
        off = self.rollouts.offsets_m
        if robot.heading_rad != 0.0:
            c, s = math.cos(robot.heading_rad), math.sin(robot.heading_rad)
            off = off @ np.array([[c, s], [-s, c]])
        return np.asarray(robot.pos_m, float)[None, None, :] + off

    def action(self, index: int) -> Action:
        v, omega = self.rollouts.commands[index]
        return UnicycleAction(v, omega)


ROLLOUT_FANS: Mapping[Kinematics, Callable[[MpcConfig], RolloutFan]] = MappingProxyType({
    "holonomic": HolonomicFan.from_config,
    "unicycle": UnicycleFan.from_config,
})
"""The fan of each kinematics, built from the MPC options."""

CostFunction = Callable[
    [np.ndarray, np.ndarray, np.ndarray, np.ndarray, Centres | None], np.ndarray
]
"""``cost(rollouts_world (R, K, 2), shapes (K, S, V, 2), goal (2,), start_m (2,),
centres_m (K, S, 2) or None) -> (R,)``; ``centres_m`` selects the pedestrian rule."""


@dataclass(frozen=True)
class RolloutCost:
    """The paper's cost (:func:`rollout_costs`) with the weights of ``config``."""

    config: MpcConfig

    def __call__(
        self, rollouts_world: np.ndarray, shapes: np.ndarray, goal: np.ndarray,
        start_m: np.ndarray, centres_m: Centres | None = None,
    ) -> np.ndarray:
        return rollout_costs(
            rollouts_world, shapes, goal, self.config, start_m=start_m, centres_m=centres_m
        )


class SamplingMpc:
    """The controller stage: picks the cheapest rollout and returns its first command.

    Fan and cost are resolved once here (injected, or the fan of ``config.kinematics``,
    :data:`ROLLOUT_FANS`, and the paper's cost): :meth:`command` does no option handling.

    Parameters
    ----------
    config : :class:`MpcConfig`.
    rollouts : a :class:`RolloutFan` (default: built from ``config``).
    cost : a :data:`CostFunction` (default: :class:`RolloutCost` of ``config``).
    """

    def __init__(
        self,
        config: MpcConfig | None = None,
        *,
        rollouts: RolloutFan | None = None,
        cost: CostFunction | None = None,
    ) -> None:
        self.config = config or MpcConfig()
        self.fan: RolloutFan = (
            rollouts if rollouts is not None else ROLLOUT_FANS[self.config.kinematics](self.config)
        )
        self.cost: CostFunction = cost if cost is not None else RolloutCost(self.config)
        self.last_costs_: np.ndarray | None = None
        self.last_index_: int | None = None

    @property
    def rollouts_(self) -> Rollouts:
        """The fan relative to the robot."""
        return self.fan.rollouts

    @property
    def n_rollouts(self) -> int:
        return int(self.fan.rollouts.offsets_m.shape[0])

    def rollouts_world(self, robot: RobotState) -> np.ndarray:
        """(R, K, 2) rollout positions in the world from the robot's pose."""
        return self.fan.world(robot)

    def command(
        self,
        robot_state: RobotState,
        shapes_over_time: np.ndarray,
        goal: np.ndarray,
        centres_m: Centres | None = None,
        people_m: np.ndarray | None = None,
    ) -> Action:
        """The first command of the cheapest rollout.

        Parameters
        ----------
        robot_state : the robot's position (and heading for the unicycle).
        shapes_over_time : (K, S, V, 2) predicted shapes for steps 1..K (S may be 0).
        goal : (2,) goal position.
        centres_m : the pedestrians of the pedestrian rule of :func:`proximity_distances`
            (:class:`EggCentres`, or (K, S, 2) centres), or None (signed distance to the shapes).
        people_m : (K, E, 2) forecast positions to keep clear of (safety filter): only the
            rollouts whose first point is at least ``config.clearance_m`` from every one of
            them at step 1 are eligible; if none is, the rollout with the largest clearance.
        """
        pts = self.fan.world(robot_state)
        costs = self.cost(pts, shapes_over_time, goal, robot_state.pos_m, centres_m)
        if people_m is not None and people_m.shape[1] and self.config.clearance_m > 0:
            gap = np.min(np.linalg.norm(pts[:, None, 0] - people_m[0][None], axis=-1), axis=1)
            safe = gap >= self.config.clearance_m
            costs = np.where(safe, costs, np.inf) if safe.any() else -gap
        best = self.fan.pick(costs, robot_state, np.asarray(goal, float))
        self.last_costs_, self.last_index_ = costs, best
        return self.fan.action(best)
