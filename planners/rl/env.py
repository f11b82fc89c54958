"""The vectorised crowdattn-rl training environment: B robots, each in its own ORCA crowd.

``VecCrowdEnv(config, n_envs, seed)`` runs B independent episodes side by side and resets each
one as it ends (auto-reset)::

    env = VecCrowdEnv(TrainEnvConfig(), n_envs=16, seed=0)
    obs = env.reset()                      # PolicyInput: robot (B, 9), humans, mask
    obs, reward, done, finished = env.step(actions)   # actions (B, 2), goal frame, x v_max

One step (``dt_s`` = 0.1 s), for each robot:

1. The action (goal frame, units of ``v_max``, clipped to ``|a| <= 1``) becomes a world
   velocity. A holonomic robot moves with it (heading = its direction). A differential-drive
   robot turns it into ``(v, omega)`` by :func:`~planners.rl.features.holonomic_to_unicycle`
   (the same rule the planner uses) and moves exactly along the arc
   (:func:`planners.sim.env.integrate_unicycle`).
2. The people advance one ORCA step (:class:`planners.sim.orca.OrcaCrowd`, the online
   benchmark's parameters), seeing the robot's start-of-step position and mean velocity unless
   the episode's robot is invisible to them. A walker leaves within 1 m of its goal; standing
   people stay.
3. Reward and outcome (:mod:`planners.rl.reward`): collision (centre distance < 0.5 m), goal
   (within ``goal_tol_m``, 0.5 m), else time-out after ``time_limit_steps`` =
   ``max(min_time_limit_s, time_limit_factor * d / v_max) / dt_s`` steps.

Crowd mix (``config.mix``, :mod:`planners.rl.crowds`; None, the default, keeps the crowds
above): each episode draws a kind, ``replay`` (recorded people replaying a training
recording, never yielding), ``blind`` (dense ORCA blind to the robot) or ``visible``, and
``env.density`` (the curriculum, set by the trainer; 1 by default) scales the crowds.

Tracker (``config.tracker``, a :class:`~planners.camera.CameraConfig`; None, the default: the
policy sees the true people): the policy sees people as a camera tracker reports them
(:func:`planners.camera.tracked_view`: field of view along the heading, range, position and
velocity noise, dropouts, restarted tracks), while collisions, rewards and ORCA use the true
people.

Seeding: episode ``c`` of robot ``i`` draws its scenario from
``np.random.default_rng([seed, stream, i, c])`` and its tracker noise from
``np.random.default_rng([seed, stream, i, c, 1])``; nothing else is random. Training uses
``stream=0`` and evaluation ``stream=1``, so the held-out episodes never occur in training.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from planners.camera import FIELD_CAMERA, CameraConfig, tracked_view
from planners.errors import ConfigError
from planners.rl.crowds import CROWD_KINDS, CrowdMixConfig, ReplayCrowd, replay_bank, sample_replay
from planners.rl.features import (
    FeatureConfig,
    action_to_world,
    goal_frame,
    holonomic_to_unicycle,
    human_features,
    predict_constant_velocity,
    robot_state,
)
from planners.rl.reward import RewardConfig, compute_reward
from planners.rl.scenarios import Scenario, ScenarioConfig, sample_scenario
from planners.sim.env import integrate_unicycle
from planners.sim.orca import OrcaConfig, OrcaCrowd
from planners.types import Outcome, Trajectories

TRAIN_STREAM = 0
EVAL_STREAM = 1
VALIDATION_STREAM = 2  # choosing among checkpoints; the held-out EVAL_STREAM stays unseen
_STANDING_LAST_FRAME = 10**9  # standing people are held (OrcaConfig.hold_until_track_end)


@dataclass(frozen=True)
class TrainEnvConfig:
    """Settings of the training environment (stored in every checkpoint).

    Attributes
    ----------
    scenario : how crowds and routes are drawn.
    features : what the policy sees.
    reward : reward weights, collision distance and goal tolerance.
    orca : the people's ORCA parameters (the online benchmark's).
    dt_s : step.
    omega_max_radps : differential-drive yaw-rate limit (45 deg/s, the paper's robot).
    time_limit_factor, min_time_limit_s : episode time limit (module docstring).
    mix : the crowd mix and curriculum (:mod:`planners.rl.crowds`); None: the original crowds.
    tracker : the people as a camera tracker reports them to the policy (module docstring);
        None: the true people.
    """

    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    features: FeatureConfig = field(default_factory=FeatureConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    orca: OrcaConfig = field(default_factory=OrcaConfig)
    dt_s: float = 0.1
    omega_max_radps: float = math.pi / 4
    time_limit_factor: float = 3.0
    min_time_limit_s: float = 10.0
    mix: CrowdMixConfig | None = None
    tracker: CameraConfig | None = None

    def __post_init__(self) -> None:
        if not (self.dt_s > 0 and self.omega_max_radps > 0 and self.time_limit_factor > 0):
            raise ConfigError("TrainEnvConfig.dt_s, omega_max_radps, time_limit_factor must be > 0")

    @property
    def max_people(self) -> int:
        if self.mix is not None:
            return self.mix.max_people
        return self.scenario.n_people[1]


def margin_mix_config(base: TrainEnvConfig | None = None) -> TrainEnvConfig:
    """The issue-23 training environment: ``base`` (default :class:`TrainEnvConfig`) with the
    crowd mix and curriculum (:class:`~planners.rl.crowds.CrowdMixConfig`), training collision
    at 0.6 m, a discomfort zone to 0.95 m that replaces the progress reward, the
    predicted-collision test at 0.6 m, predicted-collision weight 0.2 and a 6 x time limit
    (the run behind the measured margin states; ``--zone-regress`` and the TTC and
    speed-near-people terms are options on top)."""
    base = TrainEnvConfig() if base is None else base
    reward = replace(base.reward, collision_dist_m=0.6, discomfort_dist_m=0.35,
                     discomfort_replaces_progress=True, predicted_dist_m=0.6,
                     predicted_weight=0.2)
    return replace(base, reward=reward, time_limit_factor=6.0, mix=CrowdMixConfig())


def field_drive_config(base: TrainEnvConfig | None = None,
                       camera: CameraConfig = FIELD_CAMERA) -> TrainEnvConfig:
    """The field robot's training environment (issue 23, item 6): ``base`` (default
    :class:`TrainEnvConfig`) with every robot a differential drive at 0.8 m/s and 45 deg/s,
    and the people seen through ``camera`` (:data:`planners.camera.FIELD_CAMERA`: field of
    view, detection noise, dropouts and id switches)."""
    base = TrainEnvConfig() if base is None else base
    scenario = replace(base.scenario, p_unicycle=1.0, v_max_mps=(0.8, 0.8))
    return replace(base, scenario=scenario, omega_max_radps=math.radians(45.0), tracker=camera)


@dataclass(frozen=True, eq=False)
class PolicyInput:
    """A batch of observations: ``robot (B, 9)``, ``humans (B, H, D)`` float32, ``mask (B, H)``
    bool (True = a person is in the slot)."""

    robot: np.ndarray
    humans: np.ndarray
    mask: np.ndarray


@dataclass(frozen=True)
class EpisodeRecord:
    """One finished episode: robot index, its episode counter, outcome, return, length (steps),
    crowd kind (``default`` without a mix, else one of :data:`~planners.rl.crowds.CROWD_KINDS`),
    the robot's path length and its start-goal distance (m)."""

    env_index: int
    episode: int
    outcome: Outcome
    episode_return: float
    steps: int
    crowd: str = "default"
    path_m: float = math.nan
    straight_m: float = math.nan


Crowd = OrcaCrowd | ReplayCrowd


def crowd_from_scenario(sc: Scenario, orca: OrcaConfig, dt_s: float) -> OrcaCrowd:
    """An :class:`OrcaCrowd` with the scenario's people placed at frame 0.

    Each person becomes a two-row "recording": frame 0 at the start (velocity = speed towards
    the goal) and a last frame at the goal (frame 1 for walkers, so they leave on arrival;
    never for standing people).
    """
    p = sc.ped_pos_m.shape[0]
    delta = sc.ped_goal_m - sc.ped_pos_m
    dist = np.hypot(delta[:, 0], delta[:, 1])
    unit = np.divide(delta, dist[:, None], out=np.zeros_like(delta), where=dist[:, None] > 1e-9)
    vel = unit * sc.ped_speed_mps[:, None]
    last = np.where(sc.ped_standing, _STANDING_LAST_FRAME, 1).astype(np.int64)
    ids = np.arange(p, dtype=np.int64)
    frame = np.r_[np.zeros(p, np.int64), last]
    ped_id = np.r_[ids, ids]
    order = np.lexsort((ped_id, frame))
    traj = Trajectories(
        scene="rl-train", dt_s=dt_s, frame=frame[order], ped_id=ped_id[order],
        pos_m=np.vstack([sc.ped_pos_m, sc.ped_goal_m])[order], vel_mps=np.vstack([vel, vel])[order],
    )
    crowd = OrcaCrowd(traj, orca, dt_s)
    crowd.reset(0)
    return crowd


class VecCrowdEnv:
    """B training episodes stepped together (module docstring).

    Parameters
    ----------
    config : environment settings.
    n_envs : B.
    seed : base seed of every episode's scenario.
    stream : seed stream (:data:`TRAIN_STREAM` or :data:`EVAL_STREAM`).
    episode_counters : (B,) episode counter each robot starts from (resuming a training).
    """

    def __init__(
        self, config: TrainEnvConfig, n_envs: int, seed: int, stream: int = TRAIN_STREAM,
        episode_counters: np.ndarray | None = None,
    ) -> None:
        if n_envs < 1:
            raise ConfigError(f"n_envs must be >= 1, got {n_envs}")
        self.config = config
        self.n_envs = int(n_envs)
        self.seed = int(seed)
        self.stream = int(stream)
        b = self.n_envs
        self.episode_counters = (
            np.zeros(b, np.int64) if episode_counters is None
            else np.array(episode_counters, np.int64).reshape(b)
        )
        self.pos_m = np.zeros((b, 2))
        self.vel_mps = np.zeros((b, 2))
        self.heading_rad = np.zeros(b)
        self.goal_m = np.zeros((b, 2))
        self.v_max_mps = np.ones(b)
        self.unicycle = np.zeros(b, bool)
        self.visible = np.ones(b, bool)
        self.steps = np.zeros(b, np.int64)
        self.time_limit_steps = np.ones(b, np.int64)
        self.episode_return = np.zeros(b)
        self.path_m = np.zeros(b)
        self.straight_m = np.zeros(b)
        self.kind = ["default"] * b
        self.density = 1.0
        self._crowds: list[Crowd | None] = [None] * b
        self._collidable = np.zeros((b, self.config.max_people), bool)
        self._tracker_rngs = [np.random.default_rng(0) for _ in range(b)]
        self._truth = (np.zeros((b, 0, 2)), np.zeros((b, 0, 2)), np.zeros((b, 0), bool))

    # -- episodes ---------------------------------------------------------------------------
    def draw(self, i: int, episode: int) -> tuple[Scenario, Crowd, str]:
        """Robot ``i``'s episode ``episode``: scenario, its crowd and the crowd kind (a pure
        function of the seeds and ``density``)."""
        cfg = self.config
        rng = np.random.default_rng([self.seed, self.stream, i, episode])
        mix = cfg.mix
        if mix is None:
            sc = sample_scenario(rng, cfg.scenario)
            return sc, crowd_from_scenario(sc, cfg.orca, cfg.dt_s), "default"
        u = rng.random()
        if u < mix.p_replay:
            bank = replay_bank(mix.replay_recordings, mix.replay_split)
            sc, crowd = sample_replay(rng, bank, mix, cfg.scenario, density=self.density,
                                      dt_s=cfg.dt_s)
            return sc, crowd, CROWD_KINDS[0]
        if u < mix.p_replay + mix.p_blind:
            sc = sample_scenario(rng, mix.dense_scenario(cfg.scenario, self.density))
            orca = replace(cfg.orca, radius_m=mix.dense_radius_m)
            return sc, crowd_from_scenario(sc, orca, cfg.dt_s), CROWD_KINDS[1]
        sc = sample_scenario(rng, replace(cfg.scenario, p_robot_invisible=0.0))
        return sc, crowd_from_scenario(sc, cfg.orca, cfg.dt_s), CROWD_KINDS[2]

    def scenario(self, i: int, episode: int) -> Scenario:
        """The scenario of robot ``i``'s episode ``episode`` (pure function of the seeds)."""
        return self.draw(i, episode)[0]

    def _start(self, i: int) -> None:
        cfg = self.config
        sc, crowd, kind = self.draw(i, int(self.episode_counters[i]))
        self.kind[i] = kind
        self.pos_m[i] = sc.start_m
        self.goal_m[i] = sc.goal_m
        self.vel_mps[i] = 0.0
        self.heading_rad[i] = sc.heading_rad
        self.v_max_mps[i] = sc.v_max_mps
        self.unicycle[i] = sc.unicycle
        self.visible[i] = sc.robot_visible
        self.steps[i] = 0
        self.episode_return[i] = 0.0
        d = float(np.hypot(*(sc.goal_m - sc.start_m)))
        self.path_m[i] = 0.0
        self.straight_m[i] = d
        limit_s = max(cfg.min_time_limit_s, cfg.time_limit_factor * d / sc.v_max_mps)
        self.time_limit_steps[i] = math.ceil(limit_s / cfg.dt_s)
        self._crowds[i] = crowd
        self._tracker_rngs[i] = np.random.default_rng(
            [self.seed, self.stream, i, int(self.episode_counters[i]), 1])

    def reset(self) -> PolicyInput:
        """Start every robot's current episode; returns the first observations."""
        for i in range(self.n_envs):
            self._start(i)
        return self.observe()

    # -- people -----------------------------------------------------------------------------
    def people(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Padded people: ``pos (B, P, 2)``, ``vel (B, P, 2)``, ``present (B, P)``,
        P = ``config.max_people``."""
        pos, vel, present, _ = self._people()
        return pos, vel, present

    def _people(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`people` and ``collidable (B, P)``: who can cause a collision (everyone but
        replayed people who appeared less than ``mix.replay_min_age_s`` ago)."""
        b, p = self.n_envs, self.config.max_people
        pos = np.zeros((b, p, 2))
        vel = np.zeros((b, p, 2))
        present = np.zeros((b, p), bool)
        collidable = np.zeros((b, p), bool)
        for i, crowd in enumerate(self._crowds):
            if crowd is None:
                continue
            cp, cv = crowd.pos_m, crowd.vel_mps
            cc = crowd.collidable if isinstance(crowd, ReplayCrowd) else None
            n = cp.shape[0]
            if n > p:  # more people than slots (replayed crowds): the p nearest the robot
                near = np.argpartition(np.hypot(*(cp - self.pos_m[i]).T), p - 1)[:p]
                cp, cv, n = cp[near], cv[near], p
                cc = None if cc is None else cc[near]
            if n:
                pos[i, :n] = cp
                vel[i, :n] = cv
                present[i, :n] = True
                collidable[i, :n] = True if cc is None else cc
        return pos, vel, present, collidable

    def _trajectories(self) -> tuple[np.ndarray, np.ndarray]:
        fc = self.config.features
        pos, vel, present, self._collidable = self._people()
        self._truth = (pos, vel, present)
        return predict_constant_velocity(pos, vel, fc.n_pred, fc.pred_dt_s), present

    def tracked(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The people as the tracker reports them now (``config.tracker``; the true people
        without one): ``pos (B, P, 2)``, ``vel (B, P, 2)``, ``seen (B, P)``. Each call draws
        the next frame's noise."""
        pos, vel, present = self._truth
        cam = self.config.tracker
        if cam is None:
            return pos, vel, present
        out_pos, out_vel, seen = np.empty_like(pos), np.empty_like(vel), np.empty_like(present)
        for i in range(self.n_envs):  # one generator per episode: batch-independent noise
            s = slice(i, i + 1)
            out_pos[s], out_vel[s], seen[s] = tracked_view(
                pos[s], vel[s], present[s], self.pos_m[s], self.heading_rad[s], config=cam,
                rng=self._tracker_rngs[i])
        return out_pos, out_vel, seen

    def observe(self, traj: tuple[np.ndarray, np.ndarray] | None = None) -> PolicyInput:
        """The policy's view of the current states (``traj``: the true people's trajectories
        of this step, when the caller has them)."""
        cfg = self.config
        traj_m, present = self._trajectories() if traj is None else traj
        if cfg.tracker is not None:
            pos, vel, present = self.tracked()
            fc = cfg.features
            traj_m = predict_constant_velocity(pos, vel, fc.n_pred, fc.pred_dt_s)
        state, ex = robot_state(
            self.pos_m, self.vel_mps, self.heading_rad, self.goal_m, v_max_mps=self.v_max_mps,
            radius_m=cfg.reward.collision_dist_m, unicycle=self.unicycle,
            omega_max_radps=cfg.omega_max_radps,
        )
        humans, mask = human_features(self.pos_m, ex, traj_m, present, cfg.features)
        return PolicyInput(state, humans, mask)

    # -- dynamics ---------------------------------------------------------------------------
    def step(
        self, actions: np.ndarray
    ) -> tuple[PolicyInput, np.ndarray, np.ndarray, list[EpisodeRecord]]:
        """Apply ``actions (B, 2)``; returns ``(obs, reward (B,), done (B,), finished)``.

        ``obs`` of a robot whose episode ended is already the first observation of its next
        episode; ``finished`` lists the episodes that ended in this step.
        """
        cfg = self.config
        dt = cfg.dt_s
        actions = np.asarray(actions, float).reshape(self.n_envs, 2)
        old_pos = self.pos_m.copy()
        goal_before = np.hypot(*(self.goal_m - old_pos).T)
        world = action_to_world(actions, goal_frame(old_pos, self.goal_m), self.v_max_mps)
        v_cmd, w_cmd = holonomic_to_unicycle(
            world, self.heading_rad, self.v_max_mps, cfg.omega_max_radps, dt
        )
        for i in range(self.n_envs):
            if self.unicycle[i]:
                new, th = integrate_unicycle(
                    old_pos[i], float(self.heading_rad[i]), float(v_cmd[i]), float(w_cmd[i]), dt
                )
                self.pos_m[i] = new
                self.heading_rad[i] = th
                self.vel_mps[i] = v_cmd[i] * np.array([math.cos(th), math.sin(th)])
            else:
                self.pos_m[i] = old_pos[i] + world[i] * dt
                self.vel_mps[i] = world[i]
                if np.hypot(*world[i]) > 1e-9:
                    self.heading_rad[i] = math.atan2(world[i, 1], world[i, 0])
            crowd = self._crowds[i]
            assert crowd is not None
            chord = (self.pos_m[i] - old_pos[i]) / dt
            if self.visible[i]:
                crowd.step(old_pos[i], chord)
            else:
                crowd.step(None, None)
        self.steps += 1
        self.path_m += np.hypot(*(self.pos_m - old_pos).T)
        traj_m, present = self._trajectories()
        goal_after = np.hypot(*(self.goal_m - self.pos_m).T)
        r = compute_reward(goal_before, goal_after, self.pos_m, traj_m, present, config=cfg.reward,
                           collidable=self._collidable, robot_vel_mps=self.vel_mps,
                           ped_vel_mps=self._truth[1])
        self.episode_return += r.reward
        timeout = ~r.collided & ~r.reached & (self.steps >= self.time_limit_steps)
        done = r.collided | r.reached | timeout
        finished: list[EpisodeRecord] = []
        for i in map(int, np.flatnonzero(done)):
            outcome = (
                Outcome.COLLISION if r.collided[i]
                else Outcome.SUCCESS if r.reached[i] else Outcome.TIMEOUT
            )
            finished.append(EpisodeRecord(
                int(i), int(self.episode_counters[i]), outcome,
                float(self.episode_return[i]), int(self.steps[i]), self.kind[i],
                float(self.path_m[i]), float(self.straight_m[i]),
            ))
            self.episode_counters[i] += 1
            self._start(i)
        obs = self.observe(None if done.any() else (traj_m, present))
        return obs, r.reward.astype(np.float32), done, finished
