"""The issue-23 crowd mix: replayed recordings, dense blind ORCA, ORCA that sees the robot.

With :attr:`TrainEnvConfig.mix <planners.rl.env.TrainEnvConfig.mix>` set, each episode first
draws its crowd kind (:data:`CROWD_KINDS`) from its own seeded generator:

- ``replay`` (``p_replay``, 0.5): people of a training recording
  (:mod:`planners.rl.recordings`, never a test window) replay their tracks and never yield,
  as in the offline benchmark. The route (length and robot drawn as in
  :class:`~planners.rl.scenarios.ScenarioConfig`) passes, in a random direction, through the
  spot where a random recorded person will be when the robot, at full speed, is half-way;
  nobody within ``replay_start_clear_m`` of the start at the first frame (else that person is
  left out of the episode). With ``density`` d, each person of the recording is kept with
  probability ``replay_keep[0] + d * (replay_keep[1] - replay_keep[0])``; at most
  ``max_people`` nearest the robot are observed. As in the benchmark, a person who appeared
  less than ``replay_min_age_s`` (1 s) ago cannot cause a collision (they are observed and
  count for the discomfort and predicted-collision terms).
- ``blind`` (``p_blind``, 1/3): ORCA people (:mod:`planners.rl.scenarios`) blind to the robot
  with real densities: radius ``dense_radius_m`` (0.3 m), group spacing
  ``dense_spacing_m`` (0.6-0.9 m, people placed >= 0.6 m apart), groups of
  ``dense_group_size``, ``dense_people`` people (up to 50; the upper bound grows with d).
- ``visible``: the rest, the original training crowds (ORCA radius 0.5 m, 5-20 people) with the
  robot one of their neighbours.

``density`` is the curriculum: the trainer sets it to
``density_start + (1 - density_start) * min(1, env_steps / curriculum_steps)`` before every
rollout; evaluation and validation use 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planners.errors import ConfigError
from planners.rl.recordings import RECORDINGS, Split, load_recording
from planners.rl.scenarios import Scenario, ScenarioConfig
from planners.types import Trajectories

CROWD_KINDS: tuple[str, ...] = ("replay", "blind", "visible")


@dataclass(frozen=True)
class CrowdMixConfig:
    """The crowd mix and its curriculum (module docstring)."""

    p_replay: float = 0.5
    p_blind: float = 1.0 / 3.0
    replay_split: str = "train"
    replay_recordings: tuple[str, ...] = (
        "students001", "zara03", "uni_examples", "arxiepiskopi1", "eth-outside", "hotel-outside")
    replay_weights: tuple[float, ...] = (0.4, 0.15, 0.1, 0.05, 0.15, 0.15)
    replay_keep: tuple[float, float] = (0.5, 1.0)
    replay_start_clear_m: float = 1.0
    replay_min_age_s: float = 1.0
    dense_people: tuple[int, int] = (10, 50)
    dense_group_size: tuple[int, int] = (1, 5)
    dense_spacing_m: tuple[float, float] = (0.6, 0.9)
    dense_radius_m: float = 0.3
    dense_min_gap_m: float = 0.6
    max_people: int = 80
    density_start: float = 0.3
    curriculum_steps: int = 4_000_000

    def __post_init__(self) -> None:
        if not (0 <= self.p_replay <= 1 and 0 <= self.p_blind <= 1
                and self.p_replay + self.p_blind <= 1 + 1e-9):
            raise ConfigError("CrowdMixConfig: p_replay, p_blind in [0, 1] with sum <= 1")
        if self.replay_split not in ("train", "val"):
            raise ConfigError(f"CrowdMixConfig.replay_split: train or val, got "
                              f"{self.replay_split!r}")
        unknown = [r for r in self.replay_recordings if r not in RECORDINGS]
        if unknown or len(self.replay_weights) != len(self.replay_recordings):
            raise ConfigError(f"CrowdMixConfig.replay_recordings: unknown {unknown} or weights "
                              "of another length")
        if not 0 < self.dense_people[0] <= self.dense_people[1] <= self.max_people:
            raise ConfigError("CrowdMixConfig.dense_people must be 0 < min <= max <= max_people")
        if not 0 <= self.density_start <= 1 or self.curriculum_steps < 0:
            raise ConfigError("CrowdMixConfig.density_start in [0, 1], curriculum_steps >= 0")

    def density_at(self, env_steps: int) -> float:
        """The curriculum's density after ``env_steps`` training steps."""
        if self.curriculum_steps == 0:
            return 1.0
        return self.density_start + (1.0 - self.density_start) * min(
            1.0, env_steps / self.curriculum_steps)

    def dense_scenario(self, base: ScenarioConfig, density: float) -> ScenarioConfig:
        """The ScenarioConfig of a ``blind`` episode at ``density``."""
        lo, hi = self.dense_people
        top = max(lo, int(round(lo + density * (hi - lo))))
        return ScenarioConfig(
            n_people=(lo, top), group_size=self.dense_group_size,
            pattern_probs=base.pattern_probs, route_length_m=base.route_length_m,
            ped_speed_mps=base.ped_speed_mps, v_max_mps=base.v_max_mps,
            p_unicycle=base.p_unicycle, p_robot_invisible=1.0,
            member_spacing_m=self.dense_spacing_m[0],
            member_spacing_max_m=self.dense_spacing_m[1], start_clear_m=base.start_clear_m,
            min_gap_m=self.dense_min_gap_m,
        )


class Recording:
    """One recording's rows sorted by frame, with per-frame offsets and person indices."""

    def __init__(self, traj: Trajectories) -> None:
        self.name = traj.scene
        self.pos_m = np.asarray(traj.pos_m)
        self.vel_mps = np.asarray(traj.vel_mps)
        self.ids, self.person = np.unique(traj.ped_id, return_inverse=True)
        self.first_of_person = np.full(self.ids.size, np.iinfo(np.int64).max)
        np.minimum.at(self.first_of_person, self.person, traj.frame)
        n = traj.n_frames
        self.offsets = np.searchsorted(traj.frame, np.arange(n + 1))
        present = np.flatnonzero(np.diff(self.offsets) > 0)
        self.first_frame = int(present[0]) if present.size else 0
        self.last_frame = int(present[-1]) if present.size else 0
        self.n_frames = n

    def rows(self, frame: int) -> slice:
        if not 0 <= frame < self.n_frames:
            return slice(0, 0)
        return slice(int(self.offsets[frame]), int(self.offsets[frame + 1]))


class ReplayBank:
    """The recordings of one split, loaded once (``root``: the ETH/UCY data)."""

    def __init__(self, names: tuple[str, ...], split: Split, root: str | Path | None = None,
                 benchmarks: str | Path | None = None) -> None:
        self.recordings = [Recording(load_recording(n, root, split=split, benchmarks=benchmarks))
                           for n in names]


_BANKS: dict[tuple[tuple[str, ...], str], ReplayBank] = {}


def replay_bank(names: tuple[str, ...], split: str) -> ReplayBank:
    """A cached :class:`ReplayBank` (the shared data's default root)."""
    key = (tuple(names), split)
    if key not in _BANKS:
        _BANKS[key] = ReplayBank(key[0], "val" if split == "val" else "train")
    return _BANKS[key]


class ReplayCrowd:
    """Recorded people replaying from ``frame`` on; the interface of
    :class:`~planners.sim.orca.OrcaCrowd` that the env uses (``pos_m``, ``vel_mps``,
    ``step``). The robot is ignored: replayed people never yield."""

    def __init__(self, rec: Recording, frame: int, keep: np.ndarray,
                 min_age_frames: int = 10) -> None:
        self.rec = rec
        self.frame = int(frame)
        self.keep = keep
        self.min_age_frames = int(min_age_frames)
        self._load()

    def _load(self) -> None:
        r = self.rec.rows(self.frame)
        person = self.rec.person[r]
        k = self.keep[person]
        self.pos_m = self.rec.pos_m[r][k]
        self.vel_mps = self.rec.vel_mps[r][k]
        age = self.frame - self.rec.first_of_person[person[k]]
        self.collidable = age >= self.min_age_frames
        """(n,) bool: who can cause a collision (appeared at least ``min_age_frames`` ago)."""

    def step(self, robot_pos_m: np.ndarray | None = None,
             robot_vel_mps: np.ndarray | None = None) -> None:
        self.frame += 1
        self._load()


def sample_replay(
    rng: np.random.Generator, bank: ReplayBank, mix: CrowdMixConfig, base: ScenarioConfig, *,
    density: float, dt_s: float,
) -> tuple[Scenario, ReplayCrowd]:
    """One ``replay`` episode: the route (a :class:`Scenario` without ORCA people) and its
    crowd (module docstring)."""
    weights = np.asarray(mix.replay_weights, float)
    usable = np.array([rec.pos_m.shape[0] > 0 for rec in bank.recordings])
    if not usable.any():
        raise ConfigError(f"no replay recording has people in split {mix.replay_split!r}")
    weights = np.where(usable, weights, 0.0)
    rec = bank.recordings[int(rng.choice(len(weights), p=weights / weights.sum()))]
    d = rng.uniform(*base.route_length_m)
    v_max = rng.uniform(*base.v_max_mps)
    unicycle = bool(rng.random() < base.p_unicycle)
    keep_p = mix.replay_keep[0] + density * (mix.replay_keep[1] - mix.replay_keep[0])
    keep = rng.random(rec.ids.size) < keep_p
    meet = max(1, int(round(0.5 * d / v_max / dt_s)))
    start = goal = np.zeros(2)
    theta = 0.0
    f0 = rec.first_frame
    for _ in range(20):
        f0 = int(rng.integers(rec.first_frame, max(rec.first_frame + 1, rec.last_frame - meet)))
        r = rec.rows(f0 + meet)
        cand = np.flatnonzero(keep[rec.person[r]])
        if cand.size == 0:
            continue
        mid = rec.pos_m[r][int(rng.choice(cand))] + rng.uniform(-0.5, 0.5, 2)
        theta = rng.uniform(-math.pi, math.pi)
        e = np.array([math.cos(theta), math.sin(theta)])
        start, goal = mid - 0.5 * d * e, mid + 0.5 * d * e
        r0 = rec.rows(f0)
        near = np.hypot(*(rec.pos_m[r0] - start).T) < mix.replay_start_clear_m
        if not (near & keep[rec.person[r0]]).any():
            break
    r0 = rec.rows(f0)
    near = np.hypot(*(rec.pos_m[r0] - start).T) < mix.replay_start_clear_m
    keep[rec.person[r0][near]] = False  # still too close after 20 tries: left out
    heading = theta + rng.uniform(-math.pi / 4, math.pi / 4)
    empty = np.zeros((0, 2))
    sc = Scenario(start_m=start, goal_m=goal, heading_rad=float(heading), v_max_mps=float(v_max),
                  unicycle=unicycle, robot_visible=False, ped_pos_m=empty, ped_goal_m=empty,
                  ped_speed_mps=np.zeros(0), ped_standing=np.zeros(0, bool))
    return sc, ReplayCrowd(rec, f0, keep, int(round(mix.replay_min_age_s / dt_s)))


def nearest_neighbour_gaps(pos_m: np.ndarray) -> np.ndarray:
    """Each person's centre distance to the nearest other person, ``(n,)`` (empty when n < 2)."""
    pos_m = np.asarray(pos_m, float).reshape(-1, 2)
    if pos_m.shape[0] < 2:
        return np.zeros(0)
    d = np.hypot(*(pos_m[:, None, :] - pos_m[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    return np.asarray(d.min(axis=1))
