"""The composed MPC planner: perception -> grouping -> representation -> prediction -> MPC.

One class, :class:`PipelinePlanner`, runs every MPC method of the paper: it is given the
stage factories it is made of (:class:`planners.stages.PipelineStages`) and the numbers they
are built with (:class:`planners.config.PipelineConfig`); the registry
(:mod:`planners.registry`) names the combinations. The stages are described in
:mod:`planners.stages`, the representations and their per-step shapes in
:mod:`planners.layouts`.

LiDAR: the entities are scan points (:class:`planners.perception.ScanPerception`, simulator
velocities by default), their eggs shrink by 0.5 m, grouping uses
``GroupingParams.for_scene(scene, lidar=True)``. The egg size constant is per scene (UNIV 0.25,
else 0.35).

History for predictors that need one (Social-GAN): pedestrians are tracked by id. Scan points
have no identity: :class:`planners.history.TrackHistory` gives them track ids by matching every
point to the nearest point of the previous scan near where it was a step ago (position minus
velocity x dt, within ``history_gate_m``); a miss starts a new track, whose unknown past the
predictor pads. ``none`` and ``linear`` use the perception's velocities and keep no history.

Timings: every :meth:`PipelinePlanner.act` returns ``PlanResult.timings_s`` with the keys of
:data:`planners.types.STAGES` (``perception``, ``grouping``, ``representation`` (``build``
plus ``at_steps``), ``prediction`` (incl. history), ``mpc``), measured with ``perf_counter``.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from planners.config import PipelineConfig, size_const_for
from planners.errors import ConfigError, PerceptionMismatchError, PlannerNotResetError
from planners.history import TrackHistory
from planners.layouts import HullLayout
from planners.mpc import RobotState
from planners.stages import (
    ControllerStage,
    GroupingStage,
    PerceptionStage,
    PipelineStages,
    PredictionStage,
    RepresentationStage,
    StageContext,
)
from planners.types import Kinematics, Observation, Perception, PlanResult

__all__ = [
    "HullLayout",
    "PerceptionMismatchError",
    "PipelineConfig",
    "PipelinePlanner",
    "TrackHistory",
    "perception_of",
    "size_const_for",
]


def perception_of(obs: Observation) -> Perception:
    """``lidar`` when the observation carries a scan, else ``perfect``."""
    return "lidar" if obs.scan_m is not None else "perfect"


@dataclass(frozen=True, eq=False)
class _ModeStages:
    """The stages of one perception setting, built for one trial."""

    perception: PerceptionStage
    grouping: GroupingStage
    representation: RepresentationStage
    history: TrackHistory | None


class PipelinePlanner:
    """An MPC planner composed of the five stages (see the module docstring).

    Parameters
    ----------
    name : registry name.
    perceptions : the perceptions it accepts (``perfect``, ``lidar``); another raises
        :class:`~planners.errors.PerceptionMismatchError`.
    stages : the stage factories it is made of.
    config : the numbers the stages are built with (default: the paper's).
    """

    def __init__(
        self,
        *,
        name: str,
        perceptions: tuple[str, ...],
        stages: PipelineStages,
        config: PipelineConfig | None = None,
    ) -> None:
        unknown = [p for p in perceptions if p not in stages.perception]
        if unknown:
            raise ConfigError(
                f"planner {name!r}: no perception stage for {', '.join(unknown)} (known: "
                f"{', '.join(stages.perception)})"
            )
        self.name = name
        self.perceptions = tuple(perceptions)
        self.stages = stages
        self.config = config if config is not None else PipelineConfig()
        self.kinematics: Kinematics = self.config.kinematics
        self.last_shapes_: np.ndarray | None = None
        self._predictions: dict[str, PredictionStage] = {}  # per scene (model loaded once)
        self._prediction: PredictionStage | None = None
        self._controller: ControllerStage | None = None
        self._modes: dict[str, _ModeStages] = {}
        self._dt_s = 0.1

    # ---------------------------------------------------------------- lifecycle
    def _context(self, scene: str, perception: str) -> StageContext:
        factory = self.stages.perception.get(perception)
        people = factory is not None and factory.people_from_scan
        return StageContext(scene, perception, self._dt_s, self.config, people_from_scan=people)

    def _mode(self, ctx: StageContext, prediction: PredictionStage) -> _ModeStages:
        s = self.stages
        steps = prediction.history_steps
        history = (
            TrackHistory(steps, ctx.dt_s, self.config.history_gate_m) if steps > 0 else None
        )
        return _ModeStages(
            s.perception[ctx.perception](ctx), s.grouping(ctx), s.representation(ctx), history
        )

    def reset(self, *, scene: str, goal_m: np.ndarray, dt_s: float) -> None:
        """Start a trial: build the stages for ``scene`` (per-scene parameters, checkpoint).

        The first reset for a scene also warms the planner up (:meth:`_warm_up`), so that no
        step of the trial pays for loading or compiling; the trial then starts from fresh
        stages and a reset predictor, as if there had been no warm-up.
        """
        self._dt_s = float(dt_s)
        ctx = self._context(scene, self.perceptions[0])
        warm = scene not in self._predictions
        if warm:
            self._predictions[scene] = self.stages.predictor(ctx)
        prediction = self._predictions[scene]
        self._prediction = prediction
        if warm:
            self._start(scene, prediction)
            self._warm_up(scene)
        prediction.reset()
        self._start(scene, prediction)

    def _start(self, scene: str, prediction: PredictionStage) -> None:
        self._controller = self.stages.controller(self._context(scene, self.perceptions[0]))
        self._modes = {
            p: self._mode(self._context(scene, p), prediction) for p in self.perceptions
        }

    def _warm_up(self, scene: str) -> None:
        """Two steps per perception on a small made-up crowd (two walking pairs and a walker in
        front of the robot): imports, numba kernels and the predictor's first call happen here
        instead of in the first real step (a robot would otherwise stand still for 0.3-1 s)."""
        pos = np.array([[2.0, 0.6], [2.0, -0.6], [3.5, 2.0], [3.5, 3.0], [1.0, -2.0]])
        vel = np.array([[-1.0, 0.0], [-1.0, 0.0], [0.0, -1.2], [0.0, -1.2], [0.5, 0.8]])
        for perception in self.perceptions:
            for k in range(2):
                now = pos + k * self._dt_s * vel
                base = Observation(t_s=k * self._dt_s, dt_s=self._dt_s,
                                   robot_pos_m=np.zeros(2), robot_vel_mps=np.zeros(2),
                                   robot_heading_rad=0.0, goal_m=np.array([6.0, 0.0]),
                                   scene=scene)
                if perception == "lidar":
                    from planners.sim.lidar import simulate_scan

                    scan, hit = simulate_scan(np.zeros(2), now)
                    obs = dataclasses.replace(base, scan_m=scan, scan_vel_mps=vel[hit])
                else:
                    obs = dataclasses.replace(base, ped_ids=np.arange(len(pos)), ped_pos_m=now,
                                              ped_vel_mps=vel)
                self.act(obs)
        _compile_kernels()
        self.last_shapes_ = None

    # ---------------------------------------------------------------- one step
    def act(self, obs: Observation) -> PlanResult:
        """One planning step on ``obs``; the command and each stage's seconds."""
        prediction, controller = self._prediction, self._controller
        if prediction is None or controller is None:
            raise PlannerNotResetError(f"planner {self.name!r}: call reset() before act()")
        perception = perception_of(obs)
        stages = self._modes.get(perception)
        if stages is None:
            raise PerceptionMismatchError(
                f"planner {self.name!r} runs with {' / '.join(self.perceptions)} perception, "
                f"but got a {perception} observation"
                + (" (it carries a LiDAR scan)" if perception == "lidar" else " (no scan)")
            )
        clock = time.perf_counter
        t0 = clock()
        entities = stages.perception.fit_predict(obs)
        t1 = clock()
        labels = stages.grouping.group(entities)
        t2 = clock()
        robot_xy = np.asarray(obs.robot_pos_m, float)
        layout = stages.representation.build(entities, labels, robot_xy)
        t3 = clock()
        tracked = layout.tracked
        history = None
        if stages.history is not None:
            ids = np.asarray(obs.ped_ids, np.int64) if perception == "perfect" else None
            stages.history.push(entities.pos_m, entities.vel_mps, ids)
            history = stages.history.window(tracked)
        future = prediction.predict(
            entities.pos_m[tracked], layout.tracked_vel, history, self._dt_s
        )
        t4 = clock()
        shapes = layout.at_steps(future)
        centres = layout.centres_at_steps(future)
        people = layout.people_at_steps(future)
        t5 = clock()
        action = controller.command(
            RobotState(robot_xy, float(obs.robot_heading_rad)), shapes, np.asarray(obs.goal_m),
            centres, people,
        )
        t6 = clock()
        self.last_shapes_ = shapes
        return PlanResult(
            action,
            {
                "perception": t1 - t0,
                "grouping": t2 - t1,
                "representation": (t3 - t2) + (t5 - t4),
                "prediction": t4 - t3,
                "mpc": t6 - t5,
            },
        )


def _compile_kernels() -> None:
    """Run the compiled kernels that the made-up crowd of the warm-up may not reach: the
    nearest-shape search over many shapes (a grid; a few shapes are scanned without one) and
    the grid-cell grouping of 128 and more points (dense scans, large crowds)."""
    from planners.geometry.polygon import nearest_signed_distance
    from planners.grouping import cluster_points

    rng = np.random.default_rng(0)
    square = np.array([[0.0, 0.0], [0.2, 0.0], [0.2, 0.2], [0.0, 0.2]])
    for n_shapes in (2, 40):
        shapes = square + rng.uniform(-3.0, 3.0, (1, n_shapes, 1, 2))
        nearest_signed_distance(rng.uniform(-3.0, 3.0, (5, 1, 2)), shapes)
    cluster_points(rng.uniform(-3.0, 3.0, (130, 2)), 0.3)
