"""The composed MPC planner: perception -> grouping -> representation -> prediction -> MPC.

One class, :class:`PipelinePlanner`, runs every MPC method of the paper; the registry
(:mod:`planners.registry`) names the combinations. Each stage is an object with one verb:

============== ======================= =====================================================
stage          object (verb)           what it does
============== ======================= =====================================================
perception     ``fit_predict(obs)``    observation -> entities (pedestrians or scan points)
grouping       ``group(entities)``     entities -> group labels (``ped``: one per entity)
representation ``build(...)``          entities + labels -> a :class:`Layout` (shapes now,
                                       which entities to forecast); ``Layout.at_steps``
                                       turns forecasts into per-step shapes
prediction     ``predict(...)``        tracked entities -> (T, K, 2) future positions
controller     ``command(...)``        robot + (K, S, V, 2) shapes + goal -> Action
============== ======================= =====================================================

Representations
---------------
* ``ped``: every entity is its egg (20 boundary points); each egg moves rigidly with its
  entity's forecast (its shape and heading stay the current ones).
* ``hull``: a group is the convex hull of its members' eggs (G-MPC). With ``none`` and
  ``linear`` prediction the hull moves rigidly (``linear`` = the group's mean velocity, the
  paper's "shift by the group's mean velocity"); with ``sgan`` each member is forecast and the
  hull of the moved eggs is rebuilt at every step.
* ``edge``: the visible-edge pentagon (edge-MPC). The three key members (left, closest,
  right, :func:`planners.representations.group_keypoints`) are chosen now and keep their
  roles; their forecasts are turned back into a pentagon at every step, seen from the robot's
  current position, eggs with the members' current velocities.

LiDAR: the entities are scan points (:class:`planners.perception.ScanPerception`, simulator
velocities by default), their eggs shrink by 0.5 m, grouping uses
``GroupingParams.for_scene(scene, lidar=True)``. The egg size constant is per scene (UNIV 0.25,
else 0.35).

History for predictors that need one (Social-GAN): pedestrians are tracked by id. Scan points
have no identity: :class:`TrackHistory` gives them track ids by matching every point to the
nearest point of the previous scan near where it was a step ago (position minus velocity x
dt, within ``history_gate_m``); a miss starts a new track, whose unknown past the predictor
pads. ``none`` and ``linear`` use the perception's velocities and keep no
history.

Timings: every :meth:`PipelinePlanner.act` returns ``PlanResult.timings_s`` with the keys of
:data:`planners.types.STAGES` (``perception``, ``grouping``, ``representation`` (``build``
plus ``at_steps``), ``prediction`` (incl. history), ``mpc``), measured with ``perf_counter``.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np
from scipy.spatial import cKDTree

from planners.errors import ConfigError, CrowdNavError
from planners.geometry.egg import egg_boundary
from planners.geometry.hull import group_hull_spaces
from planners.grouping import GroupingParams, group_labels
from planners.mpc import MpcConfig, RobotState, SamplingMpc
from planners.perception import Entities, PedestrianPerception, ScanPerception
from planners.predictors import (
    ConstantVelocity,
    NoPrediction,
    TrajectoryPredictor,
    extrapolate,
    group_mean_velocity,
)
from planners.representations import group_keypoints, pentagons_from_members
from planners.types import Action, Kinematics, Observation, PlanResult

RepresentationName = Literal["ped", "hull", "edge"]
PredictorName = Literal["none", "linear", "sgan"]
REPRESENTATIONS: tuple[str, ...] = ("ped", "hull", "edge")
PREDICTORS: tuple[str, ...] = ("none", "linear", "sgan")

UNIV_SIZE_CONST = 0.25
DEFAULT_SIZE_CONST = 0.35


class PerceptionMismatchError(CrowdNavError, ValueError):
    """A planner got an observation of a perception it is not run with."""


def size_const_for(scene: str) -> float:
    """The egg size constant of ``scene`` (UNIV 0.25, every other scene 0.35)."""
    return UNIV_SIZE_CONST if scene.lower() == "univ" else DEFAULT_SIZE_CONST


def perception_of(obs: Observation) -> str:
    """``lidar`` when the observation carries a scan, else ``perfect``."""
    return "lidar" if obs.scan_m is not None else "perfect"


@dataclass(frozen=True)
class PipelineConfig:
    """What a :class:`PipelinePlanner` is made of, with the paper's defaults.

    Attributes
    ----------
    representation : ``ped`` (eggs), ``hull`` (G-MPC convex hulls) or ``edge`` (pentagons).
    predictor : ``none``, ``linear`` (constant velocity) or ``sgan`` (Social-GAN).
    kinematics, v_max_mps, omega_max_radps, horizon : the MPC (:class:`MpcConfig`).
    n_egg_points : boundary points per egg (20).
    edge_offset_m : depth of the pentagon behind the visible edge (1.0 m).
    lidar_egg_offset_m : egg shrink for scan points (0.5 m).
    size_const : egg size constant; None = per scene (UNIV 0.25, else 0.35).
    scan_velocity_mode : ``true`` (simulator velocities) or ``tracking``.
    scan_max_cluster_m : scan clusters with a larger bounding-box diagonal are dropped as
        static obstacles. Unlimited by default: the simulator has no walls, and a crowd of
        pedestrians walking shoulder to shoulder chains into one long cluster (DBSCAN eps
        0.5 m) that a finite limit would drop, hiding the nearest people (a real robot needs
        a limit, e.g. 3 m).
    history_gate_m : nearest-match gate of the scan-point track ids (0.5 m).
    sgan_options : keyword options of ``planners.sgan.predictor.make_sgan_predictor``.
    """

    representation: RepresentationName = "edge"
    predictor: PredictorName = "linear"
    kinematics: Kinematics = "holonomic"
    v_max_mps: float = 1.75
    omega_max_radps: float = math.pi / 4
    horizon: int = 8
    n_egg_points: int = 20
    edge_offset_m: float = 1.0
    lidar_egg_offset_m: float = 0.5
    size_const: float | None = None
    scan_velocity_mode: Literal["true", "tracking"] = "true"
    scan_max_cluster_m: float = math.inf
    history_gate_m: float = 0.5
    sgan_options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.representation not in REPRESENTATIONS:
            raise ConfigError(
                f"representation must be one of {', '.join(REPRESENTATIONS)}, "
                f"not {self.representation!r}"
            )
        if self.predictor not in PREDICTORS:
            raise ConfigError(
                f"predictor must be one of {', '.join(PREDICTORS)}, not {self.predictor!r}"
            )
        if self.n_egg_points < 3 or self.edge_offset_m < 0 or self.lidar_egg_offset_m < 0:
            raise ConfigError("need n_egg_points >= 3 and non-negative offsets")
        if self.size_const is not None and not self.size_const > 0:
            raise ConfigError(f"size_const must be positive, got {self.size_const}")
        if not self.scan_max_cluster_m > 0:
            raise ConfigError(f"scan_max_cluster_m must be positive, got {self.scan_max_cluster_m}")
        if not self.history_gate_m > 0:
            raise ConfigError(f"history_gate_m must be positive, got {self.history_gate_m}")
        self.mpc_config()  # validates the MPC options

    def mpc_config(self, dt_s: float = 0.1) -> MpcConfig:
        return MpcConfig(
            kinematics=self.kinematics,
            v_max_mps=self.v_max_mps,
            omega_max_radps=self.omega_max_radps,
            horizon=self.horizon,
            dt_s=dt_s,
        )


# --------------------------------------------------------------------------- stage protocols


class PerceptionStage(Protocol):
    def reset(self) -> None: ...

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


class RepresentationStage(Protocol):
    def build(self, entities: Entities, labels: np.ndarray, robot_xy: np.ndarray) -> Layout: ...


class ControllerStage(Protocol):
    def command(
        self, robot_state: RobotState, shapes_over_time: np.ndarray, goal: np.ndarray
    ) -> Action: ...


# --------------------------------------------------------------------------- grouping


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


# --------------------------------------------------------------------------- representations


@dataclass(frozen=True)
class EggSpec:
    """Egg model options resolved for one scene and perception."""

    n_points: int
    size_const: float
    offset_m: float

    def boundary(self, pos_m: np.ndarray, vel_mps: np.ndarray) -> np.ndarray:
        return egg_boundary(pos_m, vel_mps, self.n_points, self.size_const, self.offset_m)


def _is_static(future_m: np.ndarray) -> bool:
    return bool(np.all(future_m == future_m[:, :1]))


@dataclass(frozen=True, eq=False)
class EggLayout:
    """``ped``: one egg per entity, each moved by its entity's forecast displacement."""

    pos_m: np.ndarray  # (n, 2)
    eggs_m: np.ndarray  # (n, V, 2)
    tracked: np.ndarray
    tracked_vel: np.ndarray

    def at_steps(self, future_m: np.ndarray) -> np.ndarray:
        disp = np.transpose(future_m - self.pos_m[:, None, :], (1, 0, 2))  # (K, n, 2)
        return self.eggs_m[None] + disp[:, :, None, :]


def _pad_vertices(polys: np.ndarray, n_vertices: int) -> np.ndarray:
    """(..., V, 2) -> (..., n_vertices, 2) by repeating the last vertex (a copy)."""
    extra = n_vertices - polys.shape[-2]
    if extra <= 0:
        return polys.copy()
    tail = np.repeat(polys[..., -1:, :], extra, axis=-2)
    return np.concatenate([polys, tail], axis=-2)


@dataclass(frozen=True, eq=False)
class HullLayout:
    """``hull``: convex hull of the members' eggs; rigid when a group moves as one."""

    pos_m: np.ndarray  # (n, 2)
    eggs_m: np.ndarray  # (n, Ve, 2)
    labels: np.ndarray  # (n,)
    hulls_m: np.ndarray  # (G, V, 2) now
    tracked: np.ndarray
    tracked_vel: np.ndarray

    def at_steps(self, future_m: np.ndarray) -> np.ndarray:
        disp = future_m - self.pos_m[:, None, :]  # (n, K, 2)
        G = self.hulls_m.shape[0]
        K = disp.shape[1]
        first = np.full(G, -1, dtype=np.int64)
        first[self.labels[::-1]] = np.arange(self.labels.size)[::-1]  # first member per group
        group_disp = disp[first]  # (G, K, 2)
        shifted = self.hulls_m[None] + np.transpose(group_disp, (1, 0, 2))[:, :, None, :]
        # a group whose members all move alike (one member, no prediction, the group's mean
        # velocity) keeps its hull, shifted; only the others are rebuilt at every step
        spread = np.zeros(G)
        np.maximum.at(spread, self.labels, np.abs(disp - group_disp[self.labels]).max(axis=(1, 2)))
        rebuild = np.flatnonzero(spread > 1e-12)
        if rebuild.size == 0:
            return shifted
        moved = self.eggs_m[:, None] + disp[:, :, None, :]  # (n, K, Ve, 2)
        members = [np.flatnonzero(self.labels == g) for g in rebuild]
        new = group_hull_spaces([moved[m, k] for k in range(K) for m in members])
        new = new.reshape(K, rebuild.size, -1, 2)
        V = max(shifted.shape[2], new.shape[2])
        out = _pad_vertices(shifted, V)
        out[:, rebuild] = _pad_vertices(new, V)
        return out


@dataclass(frozen=True, eq=False)
class EdgeLayout:
    """``edge``: three key members per group, turned into a pentagon per forecast step."""

    robot_xy: np.ndarray
    keys: np.ndarray  # (G, 3) indices into the entities
    key_vel: np.ndarray  # (G, 3, 2)
    tracked: np.ndarray  # unique key indices
    tracked_vel: np.ndarray
    inverse: np.ndarray  # (G * 3,) position of each key in ``tracked``
    egg: EggSpec
    offset_m: float

    def at_steps(self, future_m: np.ndarray) -> np.ndarray:
        G = self.keys.shape[0]
        K = future_m.shape[1]
        if G == 0:
            return np.zeros((K, 0, 5, 2))
        static = _is_static(future_m)
        fut = future_m[:, :1] if static else future_m
        key_xy = fut[self.inverse].reshape(G, 3, fut.shape[1], 2).transpose(2, 0, 1, 3)
        pent = pentagons_from_members(
            self.robot_xy,
            key_xy,
            self.key_vel[None],
            self.offset_m,
            size_const=self.egg.size_const,
            egg_offset_m=self.egg.offset_m,
            n_points=self.egg.n_points,
        )
        return np.broadcast_to(pent, (K, G, 5, 2)) if static else pent


class EggRepresentation:
    def __init__(self, egg: EggSpec) -> None:
        self.egg = egg

    def build(self, entities: Entities, labels: np.ndarray, robot_xy: np.ndarray) -> EggLayout:
        pos, vel = entities.pos_m, entities.vel_mps
        return EggLayout(pos, self.egg.boundary(pos, vel), np.arange(entities.n), vel)


class HullRepresentation:
    def __init__(self, egg: EggSpec) -> None:
        self.egg = egg

    def build(self, entities: Entities, labels: np.ndarray, robot_xy: np.ndarray) -> HullLayout:
        pos, vel = entities.pos_m, entities.vel_mps
        eggs = self.egg.boundary(pos, vel)
        G = int(labels.max()) + 1 if labels.size else 0
        hulls = group_hull_spaces([eggs[labels == g] for g in range(G)])  # (G, V, 2)
        mean_vel = group_mean_velocity(vel, labels, G)[labels] if G else vel
        return HullLayout(pos, eggs, labels, hulls, np.arange(entities.n), mean_vel)


class EdgeRepresentation:
    def __init__(self, egg: EggSpec, offset_m: float) -> None:
        self.egg = egg
        self.offset_m = offset_m

    def build(self, entities: Entities, labels: np.ndarray, robot_xy: np.ndarray) -> EdgeLayout:
        pos, vel = entities.pos_m, entities.vel_mps
        keys = group_keypoints(robot_xy, pos, labels)  # (G, 3)
        tracked, inverse = np.unique(keys.ravel(), return_inverse=True)
        return EdgeLayout(
            np.asarray(robot_xy, float), keys, vel[keys], tracked, vel[tracked],
            inverse.reshape(-1), self.egg, self.offset_m,
        )


# --------------------------------------------------------------------------- history, prediction


class TrackHistory:
    """The last ``n_steps`` steps of entity positions by track id, for a predictor's history.

    Pedestrians come with ids. Scan points get them here: each new point is matched to the
    nearest point of the previous step near where it was one step ago (its position minus
    velocity x dt), within ``gate_m``; a match inherits that point's id, a miss starts a new
    track. A past is then looked up by id (NaN where the track did not exist yet).
    """

    def __init__(self, n_steps: int, dt_s: float, gate_m: float) -> None:
        self.n_steps = max(1, int(n_steps))
        self.dt_s = dt_s
        self.gate_m = gate_m
        self._frames: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=self.n_steps)
        self._prev: tuple[Any, np.ndarray] | None = None  # (k-d tree, ids) of the last step
        self._next_id = 0
        self._pos = np.zeros((0, 2))
        self._ids = np.zeros(0, dtype=np.int64)

    def _match(self, pos_m: np.ndarray, vel_mps: np.ndarray) -> np.ndarray:
        n = pos_m.shape[0]
        ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        if self._prev is not None and n:
            tree, prev_ids = self._prev
            dist, nn = tree.query(pos_m - vel_mps * self.dt_s, distance_upper_bound=self.gate_m)
            hit = np.isfinite(dist)
            ids[hit] = prev_ids[nn[hit]]
        self._next_id += n
        return ids

    def push(self, pos_m: np.ndarray, vel_mps: np.ndarray, ids: np.ndarray | None = None) -> None:
        """Add the current step's entities ((n, 2) positions and velocities, optional (n,) ids).

        Call once per step, before :meth:`window`.
        """
        pos = np.asarray(pos_m, float).reshape(-1, 2)
        if ids is None:
            ids = self._match(pos, np.asarray(vel_mps, float).reshape(-1, 2))
            self._prev = (cKDTree(pos), ids) if pos.shape[0] else None
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        order = np.argsort(ids, kind="stable")
        self._frames.append((pos[order], ids[order]))
        self._pos, self._ids = pos, ids

    def window(self, idx: np.ndarray) -> np.ndarray:
        """(T, n_steps, 2) pasts, oldest first, of the current step's entities ``idx``."""
        H = self.n_steps
        out = np.full((idx.size, H, 2), np.nan)
        if idx.size == 0:
            return out
        want = self._ids[idx]
        for j, (pos, ids) in enumerate(reversed(self._frames)):
            if ids.size == 0:
                continue
            at = np.minimum(np.searchsorted(ids, want), ids.size - 1)
            hit = ids[at] == want
            out[hit, H - 1 - j] = pos[at[hit]]
        out[:, H - 1] = self._pos[idx]  # exact even when two points share a track
        return out


class PredictionStage:
    """Forecasts the tracked entities with one of the paper's oracles."""

    def __init__(self, name: str, predictor: TrajectoryPredictor, horizon: int) -> None:
        self.name = name
        self.predictor = predictor
        self.horizon = horizon

    @property
    def needs_history(self) -> bool:
        return not isinstance(self.predictor, (NoPrediction, ConstantVelocity))

    def predict(
        self,
        pos_m: np.ndarray,
        vel_mps: np.ndarray,
        history_m: np.ndarray | None,
        dt_s: float,
    ) -> np.ndarray:
        """(T, 2) positions, (T, 2) velocities, optional (T, H, 2) pasts -> (T, K, 2)."""
        K = self.horizon
        if isinstance(self.predictor, NoPrediction):
            return np.broadcast_to(pos_m[:, None, :], (pos_m.shape[0], K, 2))
        if isinstance(self.predictor, ConstantVelocity):
            return extrapolate(pos_m, vel_mps, dt_s=dt_s, horizon=K)
        if pos_m.shape[0] == 0:
            return np.zeros((0, K, 2))
        assert history_m is not None
        fut = np.asarray(self.predictor.predict(history_m, dt_s=dt_s, horizon=K), float)
        # a track the model could not forecast stays put
        return np.where(np.isnan(fut), pos_m[:, None, :], fut)


# --------------------------------------------------------------------------- the planner


@dataclass
class _ModeStages:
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
        :class:`PerceptionMismatchError`.
    config : :class:`PipelineConfig`.
    predictor_factory : ``factory(scene) -> TrajectoryPredictor`` for ``sgan`` (default:
        ``planners.sgan.predictor.make_sgan_predictor(scene, **config.sgan_options)``), called in
        :meth:`reset`, since the checkpoint depends on the trial's scene.
    """

    def __init__(
        self,
        *,
        name: str,
        perceptions: tuple[str, ...],
        config: PipelineConfig,
        predictor_factory: Callable[[str], TrajectoryPredictor] | None = None,
    ) -> None:
        self.name = name
        self.perceptions = tuple(perceptions)
        self.config = config
        self.kinematics: Kinematics = config.kinematics
        self._predictor_factory = predictor_factory
        self._sgan_cache: dict[str, TrajectoryPredictor] = {}
        self._ready = False

    # ---------------------------------------------------------------- lifecycle
    def _make_predictor(self, scene: str) -> TrajectoryPredictor:
        name = self.config.predictor
        if name == "none":
            return NoPrediction()
        if name == "linear":
            return ConstantVelocity()
        if scene not in self._sgan_cache:
            if self._predictor_factory is not None:
                self._sgan_cache[scene] = self._predictor_factory(scene)
            else:
                from planners.sgan.predictor import make_sgan_predictor

                self._sgan_cache[scene] = make_sgan_predictor(
                    scene, **dict(self.config.sgan_options)
                )
        pred = self._sgan_cache[scene]
        reset = getattr(pred, "reset", None)
        if callable(reset):
            reset()  # same trial -> same noise stream
        return pred

    def _stages(self, perception: str, scene: str, dt_s: float) -> _ModeStages:
        c = self.config
        lidar = perception == "lidar"
        egg = EggSpec(
            c.n_egg_points,
            c.size_const if c.size_const is not None else size_const_for(scene),
            c.lidar_egg_offset_m if lidar else 0.0,
        )
        perc: PerceptionStage = (
            ScanPerception(
                velocity_mode=c.scan_velocity_mode, max_cluster_size_m=c.scan_max_cluster_m
            )
            if lidar
            else PedestrianPerception()
        )
        grouping: GroupingStage
        rep: RepresentationStage
        if c.representation == "ped":
            grouping, rep = NoGrouping(), EggRepresentation(egg)
        else:
            grouping = DbscanGrouping(GroupingParams.for_scene(scene, lidar=lidar))
            rep = (
                HullRepresentation(egg)
                if c.representation == "hull"
                else EdgeRepresentation(egg, c.edge_offset_m)
            )
        history = (
            TrackHistory(self._prediction.predictor.history_steps, dt_s, c.history_gate_m)
            if self._prediction.needs_history
            else None
        )
        return _ModeStages(perc, grouping, rep, history)

    def reset(self, *, scene: str, goal_m: np.ndarray, dt_s: float) -> None:
        """Start a trial: resolve per-scene parameters and build the stages."""
        self._scene = scene
        self._goal = np.asarray(goal_m, float)
        self._dt_s = float(dt_s)
        self._prediction = PredictionStage(
            self.config.predictor, self._make_predictor(scene), self.config.horizon
        )
        self._controller: ControllerStage = SamplingMpc(self.config.mpc_config(self._dt_s))
        self._modes = {p: self._stages(p, scene, self._dt_s) for p in self.perceptions}
        self._ready = True

    # ---------------------------------------------------------------- one step
    def act(self, obs: Observation) -> PlanResult:
        if not self._ready:
            raise CrowdNavError(f"planner {self.name!r}: call reset() before act()")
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
        future = self._prediction.predict(
            entities.pos_m[tracked], layout.tracked_vel, history, self._dt_s
        )
        t4 = clock()
        shapes = layout.at_steps(future)
        t5 = clock()
        action = self._controller.command(
            RobotState(robot_xy, float(obs.robot_heading_rad)), shapes, np.asarray(obs.goal_m)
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
