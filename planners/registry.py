"""The planner registry: one name per method of the paper.

``PLANNERS`` maps a name to a frozen :class:`PlannerSpec`; :func:`make_planner` builds a fresh
:class:`~planners.types.Planner` from it. Unknown names raise
:class:`~planners.errors.UnknownPlannerError` listing the known names.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any

import numpy as np

from planners.errors import UnknownPlannerError
from planners.types import (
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
    stages : stage name -> component name (perception, grouping, representation, predictor,
        controller), for documentation and for the stored benchmark config.
    config : keyword options; ``make_planner(name, **overrides)`` replaces entries.
    """

    name: str
    perceptions: tuple[str, ...]
    build: Callable[[PlannerSpec], Planner]
    stages: Mapping[str, str] = field(default_factory=dict)
    config: Mapping[str, Any] = field(default_factory=dict)

    def describe(self) -> dict[str, Any]:
        """Resolved configuration as plain values (stored with every benchmark row)."""
        return {"name": self.name, **dict(self.stages), **dict(self.config)}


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


def _build_pipeline(spec: PlannerSpec) -> Planner:
    """A :class:`planners.pipeline.PipelinePlanner` from the spec's config (imported lazily)."""
    from planners.pipeline import PipelineConfig, PipelinePlanner

    return PipelinePlanner(
        name=spec.name, perceptions=spec.perceptions, config=PipelineConfig(**dict(spec.config))
    )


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

# name -> (perceptions the paper runs it in (Tables I, II), representation, predictor)
_MPC_METHODS: dict[str, tuple[tuple[str, ...], str, str]] = {
    "ped-nopred": (_PERFECT, "ped", "none"),
    "ped-linear": (_PERFECT, "ped", "linear"),
    "ped-sgan": (_PERFECT, "ped", "sgan"),
    "group-nopred": (_BOTH, "hull", "none"),
    "group-linear": (_BOTH, "hull", "linear"),
    "group-sgan": (_PERFECT, "hull", "sgan"),
    "edge-mpc": (_BOTH, "edge", "sgan"),
    "lidar-nopred": (_LIDAR, "ped", "none"),
    "lidar-linear": (_LIDAR, "ped", "linear"),
}
# Not yet registered (a later issue): group-conv (G-MPC's 3D-conv image predictor; perfect and
# lidar) and crowdattn-rl (perfect); they register through ``register`` like any other spec.

_PREDICTOR_STAGE = {"none": "none", "linear": "constant-velocity", "sgan": "social-gan"}
_REPRESENTATION_STAGE = {"ped": "egg", "hull": "convex-hull", "edge": "visible-edge-pentagon"}


def _mpc_spec(name: str, perceptions: tuple[str, ...], representation: str, predictor: str):
    if representation == "hull" and predictor == "linear":
        predictor_stage = "group-mean-velocity-shift"
    else:
        predictor_stage = _PREDICTOR_STAGE[predictor]
    return PlannerSpec(
        name=name,
        perceptions=perceptions,
        build=_build_pipeline,
        stages={
            "perception": "+".join(
                {"perfect": "pedestrians", "lidar": "scan-points"}[p] for p in perceptions
            ),
            "grouping": "none" if representation == "ped" else "nested-dbscan",
            "representation": _REPRESENTATION_STAGE[representation],
            "predictor": predictor_stage,
            "controller": "sampling-mpc",
        },
        config={
            "representation": representation,
            "predictor": predictor,
            "kinematics": "holonomic",
            "v_max_mps": 1.75,
            "horizon": 8,
        },
    )


for _name, (_perceptions, _rep, _pred) in _MPC_METHODS.items():
    _REGISTRY[_name] = _mpc_spec(_name, _perceptions, _rep, _pred)

PLANNERS: Mapping[str, PlannerSpec] = MappingProxyType(_REGISTRY)


def register(spec: PlannerSpec) -> PlannerSpec:
    """Add ``spec`` to the registry (used by the modules that define planners)."""
    _REGISTRY[spec.name] = spec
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
    spec = get_spec(name)
    if overrides:
        spec = replace(spec, config={**dict(spec.config), **overrides})
    return spec.build(spec)
