"""Which planner runs onboard, how it is configured, and what it observes.

* The planner runs by its registry name (``crowdattn-rl`` included); an unknown name is a
  ``RequestFieldError`` naming ``planner``.
* Robot limits: a planner named in ``settings.unicycle_planners`` (edge-mpc and crowdattn-rl)
  is told the robot is a differential drive: it is built with ``kinematics="unicycle"`` at
  ``v_max_mps`` / ``omega_max_radps`` (edge-mpc's unicycle rollouts; crowdattn-rl's policy,
  trained over both drives and 0.8-1.75 m/s with the drive and limits in its state, turns its
  velocity into ``(v, omega)`` within those limits itself). Every other planner keeps its
  registered kinematics with ``v_max_mps`` (when its config has one), and a holonomic output
  is turned into ``(v, omega)`` by :func:`planners.agent.drive.holonomic_to_unicycle`.
  :attr:`OnboardPlanner.drive` says which drive model the planner was told; the run's status
  carries it as ``planner_drive`` (:meth:`OnboardPlanner.status_fields`).
* Perception: ``lidar`` gives the planner the scan points the tracker kept, with their cluster
  velocities (``Observation.scan_m`` / ``scan_vel_mps``); ``tracked`` gives it the tracked
  people (``Observation.ped_*``): the simulator's people with ``params.ground_truth_people``,
  else an external tracker's people where the backend has one (``RobotObservation.
  people_tracked``: the ros2 backend's ``--people-topic``), else the scan clusters' centroids.
  Default: ``lidar`` for a planner the registry runs on LiDAR,
  else ``tracked``.
* crowdattn-rl runs the robot's policy: ``settings.rl_checkpoint``, else, told the
  differential drive, the committed field-drive checkpoint
  (``planners/checkpoints/crowdattn_rl_field.pt``: trained as a differential drive at
  0.8 m/s, 45 deg/s on people seen through a camera tracker), else the registry's default
  (the benchmark's ``crowdattn_rl.pt``, Table I).
* The run's ``params`` are the planner's config overrides, except the agent's own keys
  ``ground_truth_people`` and ``record_scan`` (downsampled scan in every sample).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from planners.agent.backends.base import People, RobotObservation
from planners.agent.settings import AgentSettings
from planners.agent.tracking import TrackedScan
from planners.errors import ConfigError, DataFileError, RequestFieldError, UnknownPlannerError
from planners.registry import get_spec, make_planner
from planners.types import Observation, Planner

__all__ = ["AGENT_PARAMS", "OnboardPlanner", "build_observation", "registered_name",
           "resolve_planner"]

PerceptionName = Literal["lidar", "tracked"]
AGENT_PARAMS: tuple[str, ...] = ("ground_truth_people", "record_scan")

PLANNER_SCENE = "field"
"""The scene name planners are reset with (non-UNIV parameters; Social-GAN's zara1 model)."""


@dataclass(frozen=True)
class OnboardPlanner:
    """The planner of one run, resolved.

    Attributes
    ----------
    requested : the name the app asked for.
    name : the registered planner that runs (``requested``).
    perception : ``lidar`` or ``tracked``.
    ground_truth_people, record_scan : the agent options from ``params``.
    overrides : config overrides the planner was built with.
    drive : the drive model the planner was told: ``unicycle`` (it plans with the robot's
        differential-drive limits) or ``holonomic`` (it plans as if holonomic; the agent
        converts its output for a differential robot).
    """

    requested: str
    name: str
    perception: PerceptionName
    ground_truth_people: bool
    record_scan: bool
    overrides: Mapping[str, Any]
    drive: Literal["unicycle", "holonomic"] = "holonomic"

    def status_fields(self) -> dict[str, Any]:
        """What the run's status says about its planner: ``planner_drive``."""
        return {"planner_drive": self.drive}

    def build(self) -> Planner:
        return make_planner(self.name, **dict(self.overrides))


def registered_name(requested: str) -> str:
    """``requested`` when the registry has it; RequestFieldError('planner') otherwise."""
    try:
        get_spec(requested)
    except UnknownPlannerError as exc:
        raise RequestFieldError("planner", str(exc)) from None
    return requested


def resolve_planner(
    requested: str,
    *,
    perception: PerceptionName | None,
    params: Mapping[str, Any],
    settings: AgentSettings,
    robot: str,
) -> tuple[OnboardPlanner, Planner]:
    """Resolve and build the run's planner (see the module docstring).

    Raises RequestFieldError naming ``planner``, ``perception`` or ``params``.
    """
    name = registered_name(requested)
    spec = get_spec(name)
    if perception is None:
        perception = "lidar" if "lidar" in spec.perceptions else "tracked"
    needs = "lidar" if perception == "lidar" else "perfect"
    if needs not in spec.perceptions:
        raise RequestFieldError(
            "perception", f"planner {name!r} runs on {'/'.join(spec.perceptions)} perception; "
            f"{perception!r} needs {needs!r}")
    ground_truth = bool(params.get("ground_truth_people", False))
    if ground_truth and (robot != "sim" or perception != "tracked"):
        raise RequestFieldError(
            "params", "ground_truth_people needs the sim robot and perception 'tracked'")
    overrides: dict[str, Any] = {}
    if "v_max_mps" in spec.config:
        overrides["v_max_mps"] = settings.v_max_mps
    if name in settings.unicycle_planners:
        overrides.update(kinematics="unicycle", omega_max_radps=settings.omega_max_radps)
    if name == "crowdattn-rl":  # the robot's own policy (the benchmark's is the registry's)
        from planners.rl.checkpoint import FIELD_CHECKPOINT

        if settings.rl_checkpoint is not None:
            overrides["checkpoint"] = str(settings.rl_checkpoint)
        elif overrides.get("kinematics") == "unicycle":
            overrides["checkpoint"] = str(FIELD_CHECKPOINT)
    overrides.update({k: v for k, v in params.items() if k not in AGENT_PARAMS})
    told = overrides.get("kinematics", spec.config.get("kinematics", "holonomic"))
    onboard = OnboardPlanner(
        requested=requested, name=name, perception=perception,
        ground_truth_people=ground_truth, record_scan=bool(params.get("record_scan", False)),
        overrides=overrides, drive="unicycle" if told == "unicycle" else "holonomic",
    )
    try:
        planner = onboard.build()
    except (ConfigError, DataFileError, TypeError, ValueError) as exc:
        raise RequestFieldError("params", f"planner {name!r}: {exc}") from None
    return onboard, planner


def build_observation(
    onboard: OnboardPlanner,
    obs: RobotObservation,
    tracked: TrackedScan,
    *,
    goal_m: np.ndarray,
    dt_s: float,
) -> tuple[Observation, People]:
    """The planner's :class:`Observation` of one step, and the people it reports."""
    people = tracked.people
    if onboard.ground_truth_people and obs.people_truth is not None:
        people = obs.people_truth
    elif obs.people_tracked is not None:  # an external tracker (the ROS 2 people topic)
        people = obs.people_tracked
    common: dict[str, Any] = dict(
        t_s=obs.t_s, dt_s=dt_s, robot_pos_m=obs.xy.copy(), robot_vel_mps=obs.vel_mps.copy(),
        robot_heading_rad=obs.heading_rad, goal_m=np.asarray(goal_m, float),
        scene=PLANNER_SCENE,
    )
    if onboard.perception == "lidar":
        return Observation(**common, scan_m=tracked.points_m,
                           scan_vel_mps=tracked.point_vel_mps), people
    return Observation(**common, ped_ids=people.ids, ped_pos_m=people.pos_m,
                       ped_vel_mps=people.vel_mps), people
