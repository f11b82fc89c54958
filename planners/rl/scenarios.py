"""Random training crowds for crowdattn-rl: crossings, flows and standing groups of 1-4.

One :class:`Scenario` is a robot route and a crowd, drawn from a ``np.random.Generator``
(:func:`sample_scenario`). Never the benchmark's ETH/UCY trials: everything here is synthetic.

Geometry (route of length ``d`` from ``start`` to ``goal``, unit direction ``e``, normal
``n``); each group picks a pattern with :attr:`ScenarioConfig.pattern_probs`:

- ``cross``: the group's path crosses the route at ``start + u d e`` (``u ~ U(0.2, 0.85)``) at
  an angle of 45-135 deg to it, timed to get there roughly when the robot does
  (``t = u d / v_max * U(0.7, 1.6)``) and walking on 3-6 m past it;
- ``towards``: walks against the robot along the route (lateral offset up to 1.5 m), from
  ahead of the robot to behind its start;
- ``along``: walks the robot's way, ahead of it and slower (0.4-1.0 m/s), past the goal;
- ``standing``: stands still beside or on the route (it still yields to the robot through
  ORCA, like the other people).

Members of a group walk side by side (spacing :attr:`ScenarioConfig.member_spacing_m`, jitter
0.1 m) with a shared speed and keep their offsets at the goal. People are never placed within
``start_clear_m`` of the robot's start or within ``min_gap_m`` (1.05 m) of one another (a
person that cannot be placed after 20 tries is dropped, so a crowd may hold fewer than
drawn).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planners.errors import ConfigError

PATTERNS: tuple[str, ...] = ("cross", "towards", "along", "standing")


@dataclass(frozen=True)
class ScenarioConfig:
    """Ranges the training crowds are drawn from.

    Attributes
    ----------
    n_people : (min, max) people per episode, inclusive.
    group_size : (min, max) people per group, inclusive.
    pattern_probs : probabilities of :data:`PATTERNS`, in that order.
    route_length_m : (min, max) straight-line start-goal distance.
    ped_speed_mps : (min, max) walking speed of ``cross`` / ``towards`` groups.
    v_max_mps : (min, max) robot speed limit (uniform; 0.8 field robot .. 1.75 benchmark).
    p_unicycle : probability that the robot is differential drive.
    p_robot_invisible : probability that the people do not see the robot (ORCA ignores it).
    member_spacing_m : side-by-side spacing within a group.
    start_clear_m : nobody starts closer than this to the robot's start.
    member_spacing_max_m : None (default): every group uses ``member_spacing_m``; else each
        group draws its spacing uniformly from ``[member_spacing_m, member_spacing_max_m]``
        (the dense training crowds: 0.6-0.9 m, as in UNIV).
    min_gap_m : nobody is placed closer than this to someone already placed (1.05 m; the
        dense crowds: 0.6 m, two people of radius 0.3 m).
    """

    n_people: tuple[int, int] = (5, 20)
    group_size: tuple[int, int] = (1, 4)
    pattern_probs: tuple[float, float, float, float] = (0.5, 0.25, 0.15, 0.1)
    route_length_m: tuple[float, float] = (6.0, 12.0)
    ped_speed_mps: tuple[float, float] = (0.5, 1.5)
    v_max_mps: tuple[float, float] = (0.8, 1.75)
    p_unicycle: float = 0.5
    p_robot_invisible: float = 0.3
    member_spacing_m: float = 1.1
    start_clear_m: float = 1.5
    member_spacing_max_m: float | None = None
    min_gap_m: float = 1.05

    def __post_init__(self) -> None:
        for name in ("n_people", "group_size", "route_length_m", "ped_speed_mps", "v_max_mps"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ConfigError(f"ScenarioConfig.{name} must be 0 < min <= max, got {lo, hi}")
        p = np.asarray(self.pattern_probs, float)
        if p.shape != (len(PATTERNS),) or (p < 0).any() or abs(p.sum() - 1) > 1e-9:
            raise ConfigError(f"ScenarioConfig.pattern_probs must be 4 probabilities, got {p}")
        for name in ("p_unicycle", "p_robot_invisible"):
            if not 0 <= getattr(self, name) <= 1:
                raise ConfigError(f"ScenarioConfig.{name} must be in [0, 1]")
        if self.member_spacing_max_m is not None and not (
            0 < self.member_spacing_m <= self.member_spacing_max_m
        ):
            raise ConfigError("ScenarioConfig.member_spacing_max_m must be >= member_spacing_m > 0")
        if self.min_gap_m < 0:
            raise ConfigError("ScenarioConfig.min_gap_m must be >= 0")


@dataclass(frozen=True, eq=False)
class Scenario:
    """One episode's set-up.

    Attributes
    ----------
    start_m, goal_m : (2,) robot route.
    heading_rad : initial robot heading.
    v_max_mps : robot speed limit.
    unicycle : differential drive (True) or holonomic.
    robot_visible : whether people's ORCA sees the robot.
    ped_pos_m, ped_goal_m : (P, 2) people's start and goal.
    ped_speed_mps : (P,) preferred speed (0 = standing).
    ped_standing : (P,) bool, stands for the whole episode.
    """

    start_m: np.ndarray
    goal_m: np.ndarray
    heading_rad: float
    v_max_mps: float
    unicycle: bool
    robot_visible: bool
    ped_pos_m: np.ndarray
    ped_goal_m: np.ndarray
    ped_speed_mps: np.ndarray
    ped_standing: np.ndarray


def _group_plan(
    pattern: str, rng: np.random.Generator, start: np.ndarray, e: np.ndarray, n: np.ndarray,
    *, d: float, v_max: float, cfg: ScenarioConfig,
) -> tuple[np.ndarray, np.ndarray, float]:
    """(centre start (2,), walking direction (2,) or zeros, speed) of one group."""
    lo, hi = cfg.ped_speed_mps
    if pattern == "cross":
        u = rng.uniform(0.2, 0.85)
        angle = rng.uniform(math.pi / 4, 3 * math.pi / 4) * rng.choice([-1.0, 1.0])
        direction = math.cos(angle) * e + math.sin(angle) * n
        speed = rng.uniform(lo, hi)
        t_meet = u * d / v_max * rng.uniform(0.7, 1.6)
        crossing = start + u * d * e
        return crossing - speed * t_meet * direction, direction, speed
    if pattern == "towards":
        lateral = rng.uniform(-1.5, 1.5) * n
        return start + rng.uniform(0.6, 1.3) * d * e + lateral, -e, rng.uniform(lo, hi)
    if pattern == "along":
        lateral = rng.uniform(-1.5, 1.5) * n
        return start + rng.uniform(0.15, 0.5) * d * e + lateral, e, rng.uniform(0.4, 1.0)
    centre = start + rng.uniform(0.3, 0.8) * d * e + rng.uniform(-1.2, 1.2) * n
    return centre, np.zeros(2), 0.0


def _walk_length(pattern: str, rng: np.random.Generator, centre: np.ndarray, *,
                 start: np.ndarray, goal: np.ndarray, e: np.ndarray) -> float:
    """How far a walking group goes: past the crossing, the robot's start or the goal."""
    if pattern == "cross":
        return float(np.hypot(*(start - centre)) + rng.uniform(3.0, 6.0))
    if pattern == "towards":
        return float((centre - start) @ e + rng.uniform(1.0, 3.0))
    return float((goal - centre) @ e + rng.uniform(1.0, 3.0))


def _place(rng: np.random.Generator, slot: np.ndarray, start: np.ndarray,
           placed: list[np.ndarray], clear_m: float, *, gap_m: float = 1.05) -> np.ndarray | None:
    """A free spot at ``slot`` (0.1 m jitter), widening the jitter to 1 m after a miss."""
    for attempt in range(20):
        jitter = 0.1 if attempt == 0 else 1.0
        p = slot + rng.uniform(-jitter, jitter, 2)
        if np.hypot(*(p - start)) < clear_m:
            continue
        if placed and np.min(np.hypot(*(np.asarray(placed) - p).T)) < gap_m:
            continue
        return p
    return None


def sample_scenario(rng: np.random.Generator, config: ScenarioConfig) -> Scenario:
    """Draw one episode's route and crowd (module docstring) from ``rng``."""
    cfg = config
    d = rng.uniform(*cfg.route_length_m)
    theta = rng.uniform(-math.pi, math.pi)
    e = np.array([math.cos(theta), math.sin(theta)])
    n = np.array([-e[1], e[0]])
    start = -0.5 * d * e
    goal = 0.5 * d * e
    v_max = rng.uniform(*cfg.v_max_mps)
    unicycle = bool(rng.random() < cfg.p_unicycle)
    heading = theta + rng.uniform(-math.pi / 4, math.pi / 4)
    visible = bool(rng.random() >= cfg.p_robot_invisible)

    remaining = int(rng.integers(cfg.n_people[0], cfg.n_people[1] + 1))
    pos: list[np.ndarray] = []
    goals: list[np.ndarray] = []
    speeds: list[float] = []
    standing: list[bool] = []
    while remaining > 0:
        size = min(int(rng.integers(cfg.group_size[0], cfg.group_size[1] + 1)), remaining)
        remaining -= size
        pattern = PATTERNS[int(rng.choice(len(PATTERNS), p=cfg.pattern_probs))]
        centre, direction, speed = _group_plan(pattern, rng, start, e, n, d=d, v_max=v_max, cfg=cfg)
        side = np.array([-direction[1], direction[0]]) if speed > 0 else n
        length = _walk_length(pattern, rng, centre, start=start, goal=goal,
                              e=direction if speed > 0 else e)
        spacing = cfg.member_spacing_m
        if cfg.member_spacing_max_m is not None:
            spacing = rng.uniform(cfg.member_spacing_m, cfg.member_spacing_max_m)
        offsets = (np.arange(size) - (size - 1) / 2) * spacing
        for off in offsets:
            p = _place(rng, centre + off * side, start, pos, cfg.start_clear_m,
                       gap_m=cfg.min_gap_m)
            if p is None:
                continue  # dropped, not replaced
            pos.append(p)
            goals.append(p + length * direction if speed > 0 else p.copy())
            speeds.append(speed * (1.0 + rng.uniform(-0.05, 0.05)))
            standing.append(speed == 0)
    return Scenario(
        start_m=start, goal_m=goal, heading_rad=float(heading), v_max_mps=float(v_max),
        unicycle=unicycle, robot_visible=visible,
        ped_pos_m=np.asarray(pos, float).reshape(-1, 2),
        ped_goal_m=np.asarray(goals, float).reshape(-1, 2),
        ped_speed_mps=np.asarray(speeds, float), ped_standing=np.asarray(standing, bool),
    )
