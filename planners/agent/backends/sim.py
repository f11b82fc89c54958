"""The ``sim`` backend: the paper's field set-up in the project's simulator.

Six simulated people (3 groups of 2, :mod:`planners.agent.field`) are ORCA agents
(:class:`planners.sim.orca.OrcaCrowd`, RVO2 through ``pyrvo``) walking from their starting
positions towards their walking goals; the robot is one of their neighbours, so they react to
it. The robot is a differential drive (0.8 m/s, 45 deg/s): a command is clipped to those
limits and integrated exactly along its arc (:func:`planners.sim.env.integrate_unicycle`).
The 2D LiDAR is :func:`planners.sim.lidar.simulate_scan` from the robot's position.

Randomness, all from one ``np.random.Generator`` seeded by the run's ``seed``: every person's
start is jittered by up to ``start_jitter_m`` in x and y and its pace scaled by a factor in
``1 +- pace_jitter``; the scan carries the scanner's uniform noise. The same seed gives the
same run, sample for sample.

With ``SimRobotConfig.camera`` set (the agent's ``--sim-camera``), every observation also carries
``people_tracked``: the true people seen through that camera and tracked
(:class:`planners.agent.tracking.CameraTracker`, noise from its own generator seeded by
``[seed, 1]``, so the scan and the people are those of the same seed without a camera). A
planner on tracked people (crowdattn-rl) then runs on them, as the field robot runs on its
camera tracker; without it such a planner gets the scan clusters' centroids.

The crowd is built as a two-frame :class:`planners.types.Trajectories` (frame 0 at the start,
frame 1 at the walking goal), which is how :class:`OrcaCrowd` learns each person's start,
goal and pace; a person leaves the simulation within ``orca.goal_tol_m`` of its goal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from planners.agent.backends.base import (
    ZERO,
    CommandLog,
    People,
    RobotObservation,
    RunSetup,
)
from planners.agent.field import FIELD, FieldLayout
from planners.agent.tracking import CameraTracker
from planners.camera import CameraConfig
from planners.errors import ConfigError, CrowdNavError
from planners.sim.env import integrate_unicycle
from planners.sim.lidar import LidarConfig, simulate_scan
from planners.sim.orca import OrcaConfig, OrcaCrowd
from planners.types import Action, Kinematics, Trajectories, UnicycleAction

__all__ = ["SimBackend", "SimRobotConfig"]


@dataclass(frozen=True)
class SimRobotConfig:
    """The simulated field robot and people.

    Attributes
    ----------
    v_max_mps, omega_max_radps : differential-drive limits (0.8 m/s, 45 deg/s).
    lidar : the scanner; people are circles of ``lidar.radius_m`` (0.25 m, a torso at the
        scanner's height) and points carry +-2 cm noise.
    orca : ORCA people (radius 0.3 m; the robot is a 0.4 m neighbour).
    start_jitter_m : uniform jitter of each person's start, per axis.
    pace_jitter : each person's pace is scaled by a uniform factor in ``1 +- pace_jitter``.
    camera : a people detector and tracker on the robot (``people_tracked``); None: none.
    """

    v_max_mps: float = 0.8
    omega_max_radps: float = math.radians(45.0)
    lidar: LidarConfig = field(
        default_factory=lambda: LidarConfig(radius_m=0.25, resolution_deg=0.25, noise_m=0.02,
                                            max_range_m=30.0)
    )
    orca: OrcaConfig = field(
        default_factory=lambda: OrcaConfig(radius_m=0.3, robot_radius_m=0.4, goal_tol_m=0.5)
    )
    start_jitter_m: float = 0.15
    pace_jitter: float = 0.1
    camera: CameraConfig | None = None

    def __post_init__(self) -> None:
        if not (self.v_max_mps > 0 and self.omega_max_radps > 0):
            raise ConfigError("SimRobotConfig needs positive speed limits")
        if not (self.start_jitter_m >= 0 and 0 <= self.pace_jitter < 1):
            raise ConfigError("SimRobotConfig needs start_jitter_m >= 0, pace_jitter in [0, 1)")


def field_crowd(
    layout: FieldLayout,
    scenario: str,
    start_positions: tuple[int, ...],
    rng: np.random.Generator,
    *,
    start_jitter_m: float,
    pace_jitter: float,
) -> Trajectories:
    """The scenario's six people as a two-frame :class:`Trajectories` (ids 1..6, group g's
    members are ids 2g+1, 2g+2): frame 0 at the (jittered) start, frame 1 at the goal, both
    with the person's walking velocity."""
    starts, goals, vels = [], [], []
    for g_start, member_start, member_goal in layout.groups(scenario, start_positions):
        for s, gl in zip(member_start, member_goal, strict=True):
            s = s + rng.uniform(-start_jitter_m, start_jitter_m, 2)
            pace = g_start.speed_mps * (1.0 + rng.uniform(-pace_jitter, pace_jitter))
            d = gl - s
            starts.append(s)
            goals.append(gl)
            vels.append(d / float(np.hypot(*d)) * pace)
    n = len(starts)
    ids = np.arange(1, n + 1, dtype=np.int64)
    return Trajectories(
        scene="field",
        dt_s=1.0,  # only the frame order matters to OrcaCrowd's start and goal
        frame=np.repeat([0, 1], n).astype(np.int64),
        ped_id=np.tile(ids, 2),
        pos_m=np.vstack([np.array(starts), np.array(goals)]),
        vel_mps=np.vstack([np.array(vels)] * 2),
    )


class SimBackend:
    """The simulated field robot (see the module docstring).

    Parameters
    ----------
    config : robot, scanner and people settings.
    layout : the field space and its scenarios.
    """

    name = "sim"
    kinematics: Kinematics = "unicycle"

    def __init__(self, config: SimRobotConfig = SimRobotConfig(),
                 layout: FieldLayout = FIELD) -> None:
        self.config = config
        self.layout = layout
        self.log = CommandLog()
        self._crowd: OrcaCrowd | None = None
        self._rng = np.random.default_rng(0)
        self._camera: CameraTracker | None = None
        self._dt_s = 0.1
        self.t_s = 0.0
        self.pose = np.zeros(3)
        self.vel_mps = np.zeros(2)

    def reset(self, setup: RunSetup) -> RobotObservation:
        """Place the robot at ``setup.robot_start`` and the people by the scenario's layout."""
        self._rng = np.random.default_rng(setup.seed)
        self._dt_s = float(setup.dt_s)
        c = self.config
        self._camera = (None if c.camera is None else
                        CameraTracker(c.camera, np.random.default_rng([setup.seed, 1])))
        traj = field_crowd(
            self.layout, setup.scenario, tuple(setup.start_positions), self._rng,
            start_jitter_m=c.start_jitter_m, pace_jitter=c.pace_jitter,
        )
        self._crowd = OrcaCrowd(traj, c.orca, self._dt_s)
        self._crowd.reset(0)
        self.t_s = 0.0
        self.pose = np.array(setup.robot_start, dtype=float)
        self.vel_mps = np.zeros(2)
        return self.observe()

    def _people(self) -> People:
        if self._crowd is None:
            return People.empty()
        return People(self._crowd.ids.copy(), self._crowd.pos_m.copy(),
                      self._crowd.vel_mps.copy())

    def observe(self) -> RobotObservation:
        people = self._people()
        lc = self.config.lidar
        scan, _ = simulate_scan(
            self.pose[:2], people.pos_m, radius_m=lc.radius_m, resolution_deg=lc.resolution_deg,
            noise_m=lc.noise_m, max_range_m=lc.max_range_m, rng=self._rng,
        )
        tracked = (None if self._camera is None else
                   self._camera.update(people, t_s=self.t_s, robot_pose=self.pose))
        return RobotObservation(self.t_s, self.pose.copy(), self.vel_mps.copy(), scan, people,
                                people_tracked=tracked)

    def command(self, action: Action) -> None:
        """Drive ``action`` (``UnicycleAction``, clipped to the limits) for one period."""
        if not isinstance(action, UnicycleAction):
            raise ConfigError(f"the sim robot is a differential drive; got a {action.kind} "
                              "command")
        if self._crowd is None:
            raise CrowdNavError("SimBackend.command before reset()")
        self.log.add(self.t_s, action)
        c = self.config
        v = float(np.clip(action.v_mps, -c.v_max_mps, c.v_max_mps))
        w = float(np.clip(action.omega_radps, -c.omega_max_radps, c.omega_max_radps))
        old = self.pose[:2].copy()
        xy, heading = integrate_unicycle(old, float(self.pose[2]), v, w, self._dt_s)
        self._crowd.step(old, (xy - old) / self._dt_s)
        self.pose = np.array([xy[0], xy[1], heading])
        self.vel_mps = v * np.array([math.cos(heading), math.sin(heading)])
        self.t_s += self._dt_s

    def halt(self) -> None:
        """Zero velocity now (any thread): the robot stands until the next ``command``; the
        sim's clock does not move (it advances with ``command`` only)."""
        self.log.add(self.t_s, ZERO)
        self.vel_mps = np.zeros(2)

    def close(self) -> None:
        self._crowd = None
