"""The planner registry: one name per method of the paper.

``PLANNERS`` maps a name to a frozen :class:`PlannerSpec`; :func:`make_planner` builds a fresh
:class:`~planners.types.Planner` from it. Unknown names raise
:class:`~planners.errors.UnknownPlannerError` listing the known names. A composed MPC planner's
spec holds the typed stage factories it is made of (:class:`planners.stages.PipelineStages`);
a planner that is a whole policy has its own ``build`` function.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any

import numpy as np

from planners.config import PipelineConfig
from planners.errors import ConfigError, UnknownPlannerError
from planners.groupconv.stage import ConvHulls, MemberPasts
from planners.pipeline import PipelinePlanner
from planners.stages import (
    PEOPLE_PERCEPTION_STAGES,
    STAGE_FIELDS,
    ConstantVelocityForecast,
    ConvexHulls,
    Eggs,
    ModelForecast,
    NestedDbscan,
    NoForecast,
    PipelineStages,
    Ungrouped,
    VisibleEdges,
)
from planners.types import (
    Action,
    HolonomicAction,
    Kinematics,
    Observation,
    Planner,
    PlanResult,
    UnicycleAction,
)


@dataclass(frozen=True)
class PlannerSpec:
    """What a registered planner is made of.

    Attributes
    ----------
    name : registry name (``edge-mpc``...).
    perceptions : perception settings the paper runs it in (``perfect``, ``lidar``).
    build : ``build(spec) -> Planner``; builds a fresh planner from this spec.
    stages : stage -> component name, for a planner with its own build function (a whole
        policy, e.g. ``straight``); stored with the benchmark config.
    config : keyword options; ``make_planner(name, **overrides)`` replaces entries.
    pipeline : the typed stage factories of a composed MPC planner (its stage names come from
        them); ``make_planner(name, predictor="linear")`` swaps a stage by its name.
    """

    name: str
    perceptions: tuple[str, ...]
    build: Callable[[PlannerSpec], Planner]
    stages: Mapping[str, str] = field(default_factory=dict)
    config: Mapping[str, Any] = field(default_factory=dict)
    pipeline: PipelineStages | None = None

    def stage_names(self) -> dict[str, str]:
        """Stage -> component name (from the factories of a pipeline, else ``stages``)."""
        if self.pipeline is not None:
            return self.pipeline.names(self.perceptions)
        return dict(self.stages)

    def describe(self) -> dict[str, Any]:
        """Resolved configuration as plain values (stored with every benchmark row)."""
        return {"name": self.name, **self.stage_names(), **dict(self.config)}

    def with_overrides(self, **overrides: Any) -> PlannerSpec:
        """A copy with config entries replaced; for a pipeline, stage names swap factories."""
        if not overrides:
            return self
        named = {k: v for k, v in overrides.items() if k in STAGE_FIELDS}
        if named and self.pipeline is not None:
            rest = {k: v for k, v in overrides.items() if k not in named}
            return replace(self, pipeline=self.pipeline.with_named(**named),
                           config={**dict(self.config), **rest})
        return replace(self, config={**dict(self.config), **overrides})


class StraightPlanner:
    """Drives straight at the goal at full speed, ignoring everyone (a collision-check baseline).

    Parameters
    ----------
    v_max_mps : cruise speed.
    kinematics : ``holonomic`` (world-frame velocity) or ``unicycle`` (turns towards the goal at
        up to ``omega_max_radps``, then drives).
    """

    def __init__(
        self,
        *,
        name: str = "straight",
        v_max_mps: float = 1.75,
        kinematics: Kinematics = "holonomic",
        omega_max_radps: float = np.pi / 4,
    ) -> None:
        self.name = name
        self.kinematics: Kinematics = kinematics
        self.v_max_mps = v_max_mps
        self.omega_max_radps = omega_max_radps
        self._dt_s = 0.1

    def reset(self, *, scene: str, goal_m: np.ndarray, dt_s: float) -> None:
        self._dt_s = dt_s

    def act(self, obs: Observation) -> PlanResult:
        t0 = time.perf_counter()
        delta = np.asarray(obs.goal_m, float) - np.asarray(obs.robot_pos_m, float)
        dist = float(np.hypot(*delta))
        speed = min(self.v_max_mps, dist / self._dt_s)
        action: Action
        if self.kinematics == "holonomic":
            v = delta / dist * speed if dist > 1e-9 else np.zeros(2)
            action = HolonomicAction(v[0], v[1])
        else:
            err = float(np.arctan2(delta[1], delta[0]) - obs.robot_heading_rad)
            err = (err + np.pi) % (2 * np.pi) - np.pi
            omega = float(np.clip(err / self._dt_s, -self.omega_max_radps, self.omega_max_radps))
            fwd = speed * max(0.0, float(np.cos(err)))
            action = UnicycleAction(fwd, omega)
        return PlanResult(action, {"mpc": time.perf_counter() - t0})


def _build_straight(spec: PlannerSpec) -> Planner:
    return StraightPlanner(name=spec.name, **dict(spec.config))


def build_pipeline(spec: PlannerSpec) -> Planner:
    """A :class:`planners.pipeline.PipelinePlanner` of the spec's stages and config."""
    if spec.pipeline is None:
        raise ConfigError(f"planner {spec.name!r}: a pipeline spec needs its stage factories")
    return PipelinePlanner(name=spec.name, perceptions=spec.perceptions, stages=spec.pipeline,
                           config=PipelineConfig(**dict(spec.config)))


def pipeline_spec(name: str, perceptions: tuple[str, ...], stages: PipelineStages,
                  **config: Any) -> PlannerSpec:
    """The spec of a composed MPC planner (holonomic, 1.75 m/s, horizon 8 unless given)."""
    options = {"kinematics": "holonomic", "v_max_mps": 1.75, "horizon": 8, **config}
    return PlannerSpec(name=name, perceptions=perceptions, build=build_pipeline,
                       config=options, pipeline=stages)


_REGISTRY: dict[str, PlannerSpec] = {
    "straight": PlannerSpec(
        name="straight",
        perceptions=("perfect", "lidar"),
        build=_build_straight,
        stages={"controller": "straight"},
        config={"v_max_mps": 1.75, "kinematics": "holonomic"},
    ),
}

_PERFECT = ("perfect",)
_LIDAR = ("lidar",)
_BOTH = ("perfect", "lidar")
_PED, _GROUP = Ungrouped(), NestedDbscan()
_EGG, _HULL, _EDGE = Eggs(), ConvexHulls(), VisibleEdges()
_NONE, _LINEAR, _SGAN = NoForecast(), ConstantVelocityForecast(), ModelForecast()

# name -> (perceptions the paper runs it in (Tables I, II), the stages it is made of)
_MPC_METHODS: dict[str, tuple[tuple[str, ...], PipelineStages]] = {
    "ped-nopred": (_PERFECT, PipelineStages(_PED, _EGG, _NONE)),
    "ped-linear": (_PERFECT, PipelineStages(_PED, _EGG, _LINEAR)),
    "ped-sgan": (_PERFECT, PipelineStages(_PED, _EGG, _SGAN)),
    "group-nopred": (_BOTH, PipelineStages(_GROUP, _HULL, _NONE)),
    "group-linear": (_BOTH, PipelineStages(_GROUP, _HULL, _LINEAR)),  # hull: the group's mean v
    "group-sgan": (_PERFECT, PipelineStages(_GROUP, _HULL, _SGAN)),
    # guarded, and with LiDAR on the people in the scan (one egg per body): see edge-mpc-pure
    "edge-mpc": (_BOTH, PipelineStages(_GROUP, _EDGE, _SGAN, perception=PEOPLE_PERCEPTION_STAGES)),
    "lidar-nopred": (_LIDAR, PipelineStages(_PED, _EGG, _NONE)),
    "lidar-linear": (_LIDAR, PipelineStages(_PED, _EGG, _LINEAR)),
    # G-MPC's 3D-conv image predictor of the hulls (planners.groupconv.stage)
    "group-conv": (_BOTH, PipelineStages(_GROUP, ConvHulls(), MemberPasts())),
}

# Variants (not paper methods): the pedestrian baselines scored by the signed distance to the
# egg boundary instead of the paper's centre distance with the egg as a hit test.
_EGG_BOUNDARY = Eggs(centre_distance=False)
for _name in ("ped-nopred", "ped-linear", "ped-sgan", "lidar-nopred", "lidar-linear"):
    _perceptions, _stages = _MPC_METHODS[_name]
    _MPC_METHODS[f"{_name}-boundary"] = (_perceptions, replace(_stages,
                                                                representation=_EGG_BOUNDARY))

# The paper's edge-MPC as published: pentagons only, no personal spaces from inside an egg,
# with LiDAR on the scan points (their eggs shrunk by 0.5 m).
_MPC_METHODS["edge-mpc-pure"] = (_BOTH, PipelineStages(_GROUP, VisibleEdges(guarded=False), _SGAN))
# edge-mpc before it saw people with LiDAR: guarded pentagons on the scan points (the eggs of
# the points shrunk by 0.5 m); with perfect perception it is edge-mpc itself.
_MPC_METHODS["edge-mpc-points"] = (_BOTH, PipelineStages(_GROUP, _EDGE, _SGAN))

for _name, (_perceptions, _stages) in _MPC_METHODS.items():
    _REGISTRY[_name] = pipeline_spec(_name, _perceptions, _stages)


def _build_crowdattn(spec: PlannerSpec) -> Planner:
    """The trained crowdattn-rl policy (``planners.rl``; torch is imported only here). The
    registry names RL's planner class here, at call time; :mod:`planners.rl` never imports the
    registry (no circle)."""
    from planners.rl.planner import CrowdAttnPlanner

    return CrowdAttnPlanner(name=spec.name, **dict(spec.config))


_REGISTRY["crowdattn-rl"] = PlannerSpec(
    name="crowdattn-rl",
    perceptions=_PERFECT,  # Table I only, as in the paper
    build=_build_crowdattn,
    stages={"perception": "pedestrians", "grouping": "none",
            "representation": "20-nearest-people", "predictor": "constant-velocity",
            "controller": "attention-gru-ppo-policy"},
    config={"kinematics": "holonomic", "v_max_mps": 1.75},
)

_SHIELD_PREFIX = "shield_"


def _build_crowdattn_shield(spec: PlannerSpec) -> Planner:
    """crowdattn-rl's policy followed by the velocity-obstacle shield (:mod:`planners.shield`):
    config entries ``shield_<field>`` are the :class:`~planners.shield.ShieldConfig`, the
    others the policy's (as ``crowdattn-rl``)."""
    from planners.rl.planner import CrowdAttnPlanner
    from planners.shield import ShieldConfig, ShieldedPlanner, VelocityObstacleShield

    config = dict(spec.config)
    shield = {k.removeprefix(_SHIELD_PREFIX): v for k, v in config.items()
              if k.startswith(_SHIELD_PREFIX)}
    policy = CrowdAttnPlanner(name="crowdattn-rl", **{
        k: v for k, v in config.items() if not k.startswith(_SHIELD_PREFIX)})
    return ShieldedPlanner(name=spec.name, policy=policy, shield=VelocityObstacleShield(
        ShieldConfig(**shield), policy.v_max_mps))


# A variant (not a paper method; Table I keeps crowdattn-rl): the same committed policy, its
# command checked against the people's velocity obstacles and replaced when it would collide
# within the horizon. The shield's numbers were tuned on the RL replay validation split only
# (python -m planners.rl.shield_tune; docs/rl.md).
_REGISTRY["crowdattn-rl-shield"] = PlannerSpec(
    name="crowdattn-rl-shield",
    perceptions=_PERFECT,
    build=_build_crowdattn_shield,
    stages={**_REGISTRY["crowdattn-rl"].stages, "shield": "velocity-obstacle"},
    config={**_REGISTRY["crowdattn-rl"].config, "shield_horizon_s": 3.0,
            "shield_margin_m": 0.1, "shield_robot_radius_m": 0.3, "shield_person_radius_m": 0.2,
            "shield_n_speeds": 7, "shield_n_headings": 16, "shield_tie_tol_mps": 0.02},
)

PLANNERS: Mapping[str, PlannerSpec] = MappingProxyType(_REGISTRY)


def register(spec: PlannerSpec) -> PlannerSpec:
    """Add ``spec`` to the registry (used by the modules that define planners)."""
    _REGISTRY[spec.name] = spec
    return spec


def unregister(name: str) -> PlannerSpec:
    """Remove ``name`` from the registry and return its spec (a lab's temporary planner)."""
    spec = get_spec(name)
    del _REGISTRY[name]
    return spec


def get_spec(name: str) -> PlannerSpec:
    """The spec registered as ``name``; raises UnknownPlannerError listing the known names."""
    try:
        return PLANNERS[name]
    except KeyError:
        known = ", ".join(sorted(PLANNERS))
        raise UnknownPlannerError(f"unknown planner {name!r}; known planners: {known}") from None


def make_planner(name: str, **overrides: Any) -> Planner:
    """Build a fresh planner ``name`` with config entries replaced by ``overrides``."""
    spec = get_spec(name).with_overrides(**overrides)
    return spec.build(spec)
