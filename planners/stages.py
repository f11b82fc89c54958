"""The stages of the composed MPC planner and their typed factories.

Each stage is an object with one verb:

============== ======================= =====================================================
stage          object (verb)           what it does
============== ======================= =====================================================
perception     ``fit_predict(obs)``    observation -> entities (pedestrians or scan points)
grouping       ``group(entities)``     entities -> group labels (``none``: one per entity)
representation ``build(...)``          entities + labels -> a :class:`Layout` (shapes now,
                                       which entities to forecast), :mod:`planners.layouts`
predictor      ``predict(...)``        tracked entities -> (T, K, 2) future positions
controller     ``command(...)``        robot + (K, S, V, 2) shapes + goal -> Action
============== ======================= =====================================================

A planner is made of one factory per stage (:class:`PipelineStages`); a factory is a small
frozen dataclass with a ``name`` (stored with every benchmark row by
``PlannerSpec.describe()``) that builds its stage for a trial from a :class:`StageContext`
(scene, perception, step, :class:`~planners.config.PipelineConfig`). A new method registers
by writing a factory (e.g. a predictor over hull images) and a spec that uses it; the
catalogues below only serve ``make_planner(name, predictor="linear")``-style overrides by name.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from types import MappingProxyType
from typing import Any, ClassVar, Protocol

import numpy as np

from planners.config import PipelineConfig
from planners.errors import ConfigError
from planners.grouping import GroupingParams, group_labels
from planners.layouts import EdgeRepresentation, EggRepresentation, EggSpec, HullRepresentation
from planners.mpc import Centres, RobotState, SamplingMpc
from planners.perception import (
    Entities,
    PedestrianPerception,
    ScanPeoplePerception,
    ScanPerception,
)
from planners.predictors import TrajectoryPredictor, extrapolate
from planners.types import Action, Observation


@dataclass(frozen=True)
class StageContext:
    """What a stage is built for: one trial's ``scene``, one ``perception``, the step ``dt_s``.

    ``people_from_scan``: the LiDAR perception stage gives people (their centres), not scan
    points, so the eggs keep their full size and the grouping its perfect-perception eps.
    """

    scene: str
    perception: str
    dt_s: float
    config: PipelineConfig
    people_from_scan: bool = False

    @property
    def lidar(self) -> bool:
        return self.perception == "lidar"

    @property
    def scan_points(self) -> bool:
        """The entities are LiDAR scan points (LiDAR, and not people from the scan)."""
        return self.lidar and not self.people_from_scan

    def egg(self) -> EggSpec:
        """The egg model of this scene and perception (scan points shrink by the offset)."""
        c = self.config
        offset = c.lidar_egg_offset_m if self.scan_points else 0.0
        return EggSpec(c.n_egg_points, c.size_const_of(self.scene), offset)


# --------------------------------------------------------------------------- stage protocols


class PerceptionStage(Protocol):
    def fit_predict(self, obs: Observation) -> Entities: ...


class GroupingStage(Protocol):
    def group(self, entities: Entities) -> np.ndarray: ...


class Layout(Protocol):
    """What a representation built for one step: the entities to forecast, and the shapes.

    ``tracked`` : (T,) indices into the step's entities whose futures :meth:`at_steps` needs.
    ``tracked_vel`` : (T, 2) velocity each tracked entity is extrapolated with (``linear``).
    """

    @property
    def tracked(self) -> np.ndarray: ...

    @property
    def tracked_vel(self) -> np.ndarray: ...

    def at_steps(self, future_m: np.ndarray) -> np.ndarray:
        """(T, K, 2) forecasts of the tracked entities -> (K, S, V, 2) shapes."""
        ...

    def centres_at_steps(self, future_m: np.ndarray) -> Centres | None:
        """(K, S, 2) the centre of every shape when the MPC scores centre distances (the
        paper's pedestrian rule, :func:`planners.mpc.proximity_distances`), or those centres
        with the nearest pedestrian's analytic egg (:class:`planners.mpc.EggCentres`), else
        None."""
        ...

    def people_at_steps(self, future_m: np.ndarray) -> np.ndarray | None:
        """(K, E, 2) forecast positions the first rollout step must keep clear of (the safety
        filter of guarded edge-MPC), else None."""
        ...


class RepresentationStage(Protocol):
    def build(self, entities: Entities, labels: np.ndarray, robot_xy: np.ndarray) -> Layout: ...


class PredictionStage(Protocol):
    """Forecasts the tracked entities.

    ``history_steps`` : rows of past positions :meth:`predict` reads (0: it needs none).
    """

    @property
    def history_steps(self) -> int: ...

    def reset(self) -> None:
        """Start a trial (a stochastic predictor restarts its noise stream)."""
        ...

    def predict(
        self, pos_m: np.ndarray, vel_mps: np.ndarray, history_m: np.ndarray | None, dt_s: float
    ) -> np.ndarray:
        """(T, 2) positions, (T, 2) velocities, optional (T, H, 2) pasts -> (T, K, 2)."""
        ...


class ControllerStage(Protocol):
    def command(
        self,
        robot_state: RobotState,
        shapes_over_time: np.ndarray,
        goal: np.ndarray,
        centres_m: Centres | None = None,
        people_m: np.ndarray | None = None,
    ) -> Action: ...


# --------------------------------------------------------------------------- stages


class NoGrouping:
    """Every entity is its own group (the ``ped`` representations)."""

    def group(self, entities: Entities) -> np.ndarray:
        return np.arange(entities.n, dtype=np.int64)


class DbscanGrouping:
    """The nested-DBSCAN grouping of :func:`planners.grouping.group_labels`."""

    def __init__(self, params: GroupingParams) -> None:
        self.params = params

    def group(self, entities: Entities) -> np.ndarray:
        return group_labels(entities.pos_m, entities.vel_mps, self.params)


class StayPrediction:
    """``none``: every tracked entity stays where it is now."""

    history_steps = 0

    def __init__(self, horizon: int) -> None:
        self.horizon = horizon

    def reset(self) -> None:
        pass

    def predict(
        self, pos_m: np.ndarray, vel_mps: np.ndarray, history_m: np.ndarray | None, dt_s: float
    ) -> np.ndarray:
        return np.broadcast_to(pos_m[:, None, :], (pos_m.shape[0], self.horizon, 2))


class LinearPrediction(StayPrediction):
    """``linear``: every tracked entity keeps the velocity its layout gives it."""

    def predict(
        self, pos_m: np.ndarray, vel_mps: np.ndarray, history_m: np.ndarray | None, dt_s: float
    ) -> np.ndarray:
        return extrapolate(pos_m, vel_mps, dt_s=dt_s, horizon=self.horizon)


class ModelPrediction:
    """A :class:`~planners.predictors.TrajectoryPredictor` fed with the tracked pasts."""

    def __init__(self, predictor: TrajectoryPredictor, horizon: int) -> None:
        self.predictor = predictor
        self.horizon = horizon
        self.history_steps = max(1, int(predictor.history_steps))

    def reset(self) -> None:
        reset = getattr(self.predictor, "reset", None)
        if callable(reset):
            reset()  # same trial -> same noise stream

    def predict(
        self, pos_m: np.ndarray, vel_mps: np.ndarray, history_m: np.ndarray | None, dt_s: float
    ) -> np.ndarray:
        K = self.horizon
        if pos_m.shape[0] == 0:
            return np.zeros((0, K, 2))
        if history_m is None:
            raise ConfigError("a model predictor needs the tracked entities' history")
        fut = np.asarray(self.predictor.predict(history_m, dt_s=dt_s, horizon=K), float)
        # a track the model could not forecast stays put
        return np.where(np.isnan(fut), pos_m[:, None, :], fut)


# --------------------------------------------------------------------------- factories


class StageFactory(Protocol):
    """Builds one stage for a trial; ``name`` is what ``describe()`` stores."""

    @property
    def name(self) -> str: ...


class PerceptionFactory(StageFactory, Protocol):
    """``people_from_scan``: a LiDAR stage whose entities are people, not scan points."""

    @property
    def people_from_scan(self) -> bool: ...

    def __call__(self, ctx: StageContext) -> PerceptionStage: ...


class GroupingFactory(StageFactory, Protocol):
    def __call__(self, ctx: StageContext) -> GroupingStage: ...


class RepresentationFactory(StageFactory, Protocol):
    def __call__(self, ctx: StageContext) -> RepresentationStage: ...


class PredictorFactory(StageFactory, Protocol):
    def __call__(self, ctx: StageContext) -> PredictionStage: ...


class ControllerFactory(StageFactory, Protocol):
    def __call__(self, ctx: StageContext) -> ControllerStage: ...


@dataclass(frozen=True)
class Pedestrians:
    """Perfect perception: the entities are the pedestrians."""

    name: ClassVar[str] = "pedestrians"
    people_from_scan: ClassVar[bool] = False

    def __call__(self, ctx: StageContext) -> PerceptionStage:
        return PedestrianPerception()


@dataclass(frozen=True)
class ScanPoints:
    """LiDAR perception: the entities are the scan points (DBSCAN clusters, velocities)."""

    name: ClassVar[str] = "scan-points"
    people_from_scan: ClassVar[bool] = False

    def __call__(self, ctx: StageContext) -> PerceptionStage:
        c = ctx.config
        return ScanPerception(
            velocity_mode=c.scan_velocity_mode, max_cluster_size_m=c.scan_max_cluster_m
        )


@dataclass(frozen=True)
class ScanPeople:
    """LiDAR perception: the entities are the people in the scan, one per body (its circle
    centre and velocity, :class:`~planners.perception.ScanPeoplePerception`); their eggs are
    full size, the grouping that of perfect perception."""

    name: ClassVar[str] = "scan-people"
    people_from_scan: ClassVar[bool] = True

    def __call__(self, ctx: StageContext) -> PerceptionStage:
        c = ctx.config
        return ScanPeoplePerception(
            radius_m=c.scan_person_radius_m, eps_m=c.scan_person_eps_m,
            min_points=c.scan_person_min_points, max_cluster_size_m=c.scan_max_cluster_m,
            velocity_mode=c.scan_velocity_mode, split=c.scan_person_split,
        )


@dataclass(frozen=True)
class Ungrouped:
    name: ClassVar[str] = "none"

    def __call__(self, ctx: StageContext) -> GroupingStage:
        return NoGrouping()


@dataclass(frozen=True)
class NestedDbscan:
    """The scene's nested-DBSCAN parameters (LiDAR: 0.5 m less position eps)."""

    name: ClassVar[str] = "nested-dbscan"

    def __call__(self, ctx: StageContext) -> GroupingStage:
        return DbscanGrouping(GroupingParams.for_scene(ctx.scene, lidar=ctx.scan_points))


@dataclass(frozen=True)
class Eggs:
    """One egg per entity. ``centre_distance`` (default, the paper's ped-* rule): the MPC
    scores the distance to the nearest entity's centre, the egg only a hit test (``ped``);
    False: the signed distance to the egg boundary (``ped-boundary``)."""

    centre_distance: bool = True

    @property
    def name(self) -> str:
        return "ped" if self.centre_distance else "ped-boundary"

    def __call__(self, ctx: StageContext) -> RepresentationStage:
        return EggRepresentation(ctx.egg(), centre_distance=self.centre_distance)


@dataclass(frozen=True)
class ConvexHulls:
    name: ClassVar[str] = "hull"

    def __call__(self, ctx: StageContext) -> RepresentationStage:
        return HullRepresentation(ctx.egg())


@dataclass(frozen=True)
class VisibleEdges:
    """The visible-edge pentagons; ``guarded`` (default, ``edge``): the key members' and the
    nearby entities' eggs join the obstacle set and the closest role has hysteresis
    (:class:`~planners.layouts.EdgeRepresentation`); False (``edge-pure``): the paper's."""

    guarded: bool = True

    @property
    def name(self) -> str:
        return "edge" if self.guarded else "edge-pure"

    def __call__(self, ctx: StageContext) -> RepresentationStage:
        c = ctx.config
        egg = ctx.egg()
        guard_egg = None  # the pentagons' members' eggs
        if ctx.scan_points and c.edge_guard_lidar_offset_m is not None:
            guard_egg = replace(egg, offset_m=c.edge_guard_lidar_offset_m)
        return EdgeRepresentation(egg, c.edge_offset_m, guarded=self.guarded,
                                  guard_m=c.edge_guard_m, hysteresis_m=c.edge_hysteresis_m,
                                  dt_s=ctx.dt_s, guard_egg=guard_egg,
                                  scan_filter=c.edge_lidar_filter)


@dataclass(frozen=True)
class NoForecast:
    name: ClassVar[str] = "none"

    def __call__(self, ctx: StageContext) -> PredictionStage:
        return StayPrediction(ctx.config.horizon)


@dataclass(frozen=True)
class ConstantVelocityForecast:
    name: ClassVar[str] = "linear"

    def __call__(self, ctx: StageContext) -> PredictionStage:
        return LinearPrediction(ctx.config.horizon)


def _sgan_for(ctx: StageContext) -> TrajectoryPredictor:
    from planners.sgan.predictor import make_sgan_predictor  # torch only when needed

    return make_sgan_predictor(ctx.scene, **dict(ctx.config.sgan_options))


@dataclass(frozen=True)
class ModelForecast:
    """A trajectory model built per scene: ``make(ctx) -> TrajectoryPredictor``.

    The default is Social-GAN with the checkpoint whose held-out scene is the trial's
    (``planners.sgan.predictor.make_sgan_predictor(scene, **config.sgan_options)``).
    """

    make: Callable[[StageContext], TrajectoryPredictor] = _sgan_for
    name: str = "sgan"

    def __call__(self, ctx: StageContext) -> PredictionStage:
        return ModelPrediction(self.make(ctx), ctx.config.horizon)


@dataclass(frozen=True)
class SamplingMpcController:
    """The sampling MPC (:class:`planners.mpc.SamplingMpc`) with the config's options."""

    name: ClassVar[str] = "sampling-mpc"

    def __call__(self, ctx: StageContext) -> ControllerStage:
        return SamplingMpc(ctx.config.mpc_config(ctx.dt_s))


PERCEPTION_STAGES: Mapping[str, PerceptionFactory] = MappingProxyType({
    "perfect": Pedestrians(), "lidar": ScanPoints(),
})
"""The perception stage of each perception setting (a scan means LiDAR)."""

PEOPLE_PERCEPTION_STAGES: Mapping[str, PerceptionFactory] = MappingProxyType({
    "perfect": Pedestrians(), "lidar": ScanPeople(),
})
"""The same with the people in the scan instead of its points (edge-MPC's LiDAR default)."""


@dataclass(frozen=True)
class PipelineStages:
    """The factories a composed planner is made of (perception: :data:`PERCEPTION_STAGES`)."""

    grouping: GroupingFactory
    representation: RepresentationFactory
    predictor: PredictorFactory
    controller: ControllerFactory = SamplingMpcController()
    perception: Mapping[str, PerceptionFactory] = field(default_factory=lambda: PERCEPTION_STAGES)

    def names(self, perceptions: tuple[str, ...]) -> dict[str, str]:
        """Stage -> factory name, as ``describe()`` stores them (perception joined by ``+``)."""
        return {
            "perception": "+".join(self.perception[p].name for p in perceptions),
            "grouping": self.grouping.name,
            "representation": self.representation.name,
            "predictor": self.predictor.name,
            "controller": self.controller.name,
        }

    def with_named(self, **names: str) -> PipelineStages:
        """A copy with stages swapped for the catalogued factories of those names."""
        swaps: dict[str, Any] = {}
        for stage, name in names.items():
            catalogue = CATALOGUES[stage]
            if name not in catalogue:
                known = ", ".join(sorted(catalogue))
                raise ConfigError(f"{stage} must be one of {known}, not {name!r}")
            swaps[stage] = catalogue[name]
        return replace(self, **swaps)


def _by_name(*factories: StageFactory) -> Mapping[str, Any]:
    return MappingProxyType({f.name: f for f in factories})


CATALOGUES: Mapping[str, Mapping[str, Any]] = MappingProxyType({
    "grouping": _by_name(Ungrouped(), NestedDbscan()),
    "representation": _by_name(Eggs(), Eggs(centre_distance=False), ConvexHulls(),
                               VisibleEdges(), VisibleEdges(guarded=False)),
    "predictor": _by_name(NoForecast(), ConstantVelocityForecast(), ModelForecast()),
    "controller": _by_name(SamplingMpcController()),
})
"""Stage -> name -> factory, for overrides by name (``make_planner(..., predictor="linear")``)."""

STAGE_FIELDS: frozenset[str] = frozenset(f.name for f in fields(PipelineStages)) - {"perception"}
