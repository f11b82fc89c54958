"""Reactive pedestrians for the online benchmark: ORCA agents through ``pyrvo`` (RVO2).

Each recorded pedestrian becomes an ORCA agent that steers from where it is towards its
*recorded final position*. The online benchmark follows the paper's code's rules
(:meth:`OrcaConfig.paper_code`, the default of ``SimConfig.orca``; its ``--react`` simulator,
``sim/simulator.py::rvo_step`` / ``step``), named first below; the field defaults of
:class:`OrcaConfig` are our earlier rule, named second (the RL training crowds and the agent's
simulated people keep it):

- It appears at its first recorded frame at its recorded position and velocity (pedestrians
  already present at the trial's start frame start at their recorded state of that frame).
- Preferred velocity (``pref_speed``): ``robot-speed``: towards the goal at
  ``pref_speed_mps`` = 1.75 m/s, the robot's top speed, for everyone, zero once within
  ``goal_tol_m`` of the goal. ``mean-recorded`` (ours, the field default): at the pedestrian's mean
  recorded speed (mean ``|v|`` over its track), slowed to ``distance / dt`` near the goal.
- Maximum speed: ``max(|v| now, 1.75 m/s)`` with ``robot-speed``; ``max(mean speed, 1.75
  m/s)`` with ``mean-recorded`` (REFERENCE section 2: ``max(|v|, 1.75)``).
- It leaves the simulation once within ``goal_tol_m`` (1 m) of its goal after a step
  (``hold_until_track_end=False``); those who leave go before the newcomers of the
  frame are added, and nobody leaves at the reset. ``hold_until_track_end=True`` (ours,
  the field default) also requires its last recorded frame to have passed (people who stand
  still in the data would otherwise vanish the moment they appear), with our earlier bookkeeping
  (newcomers first, departures also at the reset).
- The robot is one more agent that every pedestrian sees as a neighbour (``robot_as``):
  ``goal-seeking``: at its position at the start of the step, with velocity zero and
  a preferred velocity towards its goal at ``robot_max_speed_mps``, radius ``robot_radius_m``
  (the paper's code adds it so); ``command`` (ours, the field default): with the robot's
  actual velocity of the step as velocity and preferred velocity. Either way ORCA's answer
  for the robot is discarded (the robot is not steered by ORCA), and pedestrians assume the
  robot takes half of the avoidance, as ORCA agents assume of each other.

``pyrvo`` cannot remove agents, and its ``clear_agents`` leaves stale pointers in the k-d tree,
so each step builds a fresh ``RVOSimulator`` with the agents present (the paper's code does the
same). RVO2 agents keep no state between steps beyond position and velocity, so this is
exactly one ORCA step (about 0.2 ms for 30 agents). RVO2 computes in float32: positions agree
with float64 to about 1e-6 m.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import pyrvo

from planners.errors import ConfigError
from planners.types import Trajectories

__all__ = ["OrcaConfig", "OrcaCrowd", "PedestrianTracks"]


@dataclass(frozen=True)
class OrcaConfig:
    """ORCA parameters (REFERENCE section 2).

    Attributes
    ----------
    neighbor_dist_m : how far an agent looks for neighbours.
    max_neighbors : how many neighbours it considers.
    time_horizon_s : ORCA time horizon for other agents.
    time_horizon_obst_s : time horizon for static obstacles (none in these scenes).
    radius_m : pedestrian radius.
    min_max_speed_mps : an agent's maximum speed is ``max(|v| now, this)`` (``robot-speed``)
        or ``max(mean recorded speed, this)`` (``mean-recorded``).
    pref_speed : ``robot-speed`` (the paper's code) or ``mean-recorded`` (ours, default).
    pref_speed_mps : the preferred speed of every agent with ``robot-speed``.
    robot_as : how the robot agent enters ORCA: ``goal-seeking`` (the paper's code) or
        ``command`` (ours, default).
    robot_radius_m : radius of the robot agent as the pedestrians see it.
    robot_max_speed_mps : the robot agent's top speed (``goal-seeking``).
    goal_tol_m : an agent leaves within this distance of its recorded final position.
    hold_until_track_end : also require the agent's last recorded frame to have passed (ours,
        default; see the module docstring).
    """

    neighbor_dist_m: float = 2.5
    max_neighbors: int = 10
    time_horizon_s: float = 0.8
    time_horizon_obst_s: float = 2.0
    radius_m: float = 0.5
    min_max_speed_mps: float = 1.75
    pref_speed: Literal["robot-speed", "mean-recorded"] = "mean-recorded"
    pref_speed_mps: float = 1.75
    robot_as: Literal["goal-seeking", "command"] = "command"
    robot_radius_m: float = 0.5
    robot_max_speed_mps: float = 1.75
    goal_tol_m: float = 1.0
    hold_until_track_end: bool = True

    @classmethod
    def paper_code(cls) -> OrcaConfig:
        """The paper's code's online rule (its ``--react``), the benchmark's default
        (``planners.sim.env.SimConfig.orca``, issue 21). The field defaults are our earlier rule,
        which the RL training crowds and the agent's simulated people keep."""
        return cls(pref_speed="robot-speed", robot_as="goal-seeking", hold_until_track_end=False)

    def __post_init__(self) -> None:
        for name in ("neighbor_dist_m", "time_horizon_s", "time_horizon_obst_s", "radius_m"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"OrcaConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.max_neighbors < 1:
            raise ConfigError(f"OrcaConfig.max_neighbors must be >= 1, got {self.max_neighbors}")
        if min(self.min_max_speed_mps, self.robot_radius_m, self.goal_tol_m,
               self.pref_speed_mps, self.robot_max_speed_mps) < 0:
            raise ConfigError("OrcaConfig speeds, robot radius and goal_tol_m must be >= 0")
        if self.pref_speed not in ("robot-speed", "mean-recorded"):
            raise ConfigError(f"OrcaConfig.pref_speed must be robot-speed or mean-recorded, "
                              f"not {self.pref_speed!r}")
        if self.robot_as not in ("goal-seeking", "command"):
            raise ConfigError(f"OrcaConfig.robot_as must be goal-seeking or command, "
                              f"not {self.robot_as!r}")


@dataclass(frozen=True, eq=False)
class PedestrianTracks:
    """One row per pedestrian of a :class:`Trajectories`, sorted by id.

    Attributes
    ----------
    ped_id : (P,) int64 ids, ascending.
    first_frame, last_frame : (P,) int64 first and last recorded frames.
    first_pos_m, first_vel_mps : (P, 2) recorded state at the first frame.
    goal_m : (P, 2) recorded final position.
    mean_speed_mps : (P,) mean recorded ``|v|``.
    """

    ped_id: np.ndarray
    first_frame: np.ndarray
    last_frame: np.ndarray
    first_pos_m: np.ndarray
    first_vel_mps: np.ndarray
    goal_m: np.ndarray
    mean_speed_mps: np.ndarray

    @classmethod
    def from_trajectories(cls, traj: Trajectories) -> PedestrianTracks:
        if traj.frame.size == 0:
            z = np.zeros(0, dtype=np.int64)
            return cls(z, z, z, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))
        order = np.lexsort((traj.frame, traj.ped_id))
        pid = traj.ped_id[order]
        starts = np.flatnonzero(np.r_[True, pid[1:] != pid[:-1]])
        ends = np.r_[starts[1:], pid.size] - 1
        frame = traj.frame[order]
        pos = traj.pos_m[order]
        vel = traj.vel_mps[order]
        speed = np.hypot(vel[:, 0], vel[:, 1])
        counts = ends - starts + 1
        return cls(
            ped_id=pid[starts].astype(np.int64),
            first_frame=frame[starts].astype(np.int64),
            last_frame=frame[ends].astype(np.int64),
            first_pos_m=pos[starts].astype(float),
            first_vel_mps=vel[starts].astype(float),
            goal_m=pos[ends].astype(float),
            mean_speed_mps=np.add.reduceat(speed, starts) / counts,
        )

    def rows(self, ids: np.ndarray) -> np.ndarray:
        """Row index of each id in ``ids`` (all must be known)."""
        return np.searchsorted(self.ped_id, ids)


class OrcaCrowd:
    """The pedestrians of one scene as ORCA agents, advanced one frame per :meth:`step`.

    Parameters
    ----------
    trajectories : the recorded scene (frames at ``dt_s``).
    config : ORCA parameters.
    dt_s : simulation step (one frame of ``trajectories``).

    Attributes (after :meth:`reset`)
    --------------------------------
    frame : current frame index.
    ids : (n,) int64 ids of the agents present.
    pos_m, vel_mps : (n, 2) their state.
    first_frame : (n,) int64 frame each one appeared (for the appearance grace rule).
    """

    def __init__(
        self, trajectories: Trajectories, config: OrcaConfig = OrcaConfig(), dt_s: float = 0.1
    ) -> None:
        if not dt_s > 0:
            raise ConfigError(f"dt_s must be > 0, got {dt_s}")
        self.config = config
        self.dt_s = float(dt_s)
        self.tracks = PedestrianTracks.from_trajectories(trajectories)
        self._traj = trajectories
        by_first = np.argsort(self.tracks.first_frame, kind="stable")
        self._rows_by_first = by_first
        self._first_sorted = self.tracks.first_frame[by_first]
        self.frame = 0
        self._rows = np.zeros(0, dtype=np.int64)
        self.pos_m = np.zeros((0, 2))
        self.vel_mps = np.zeros((0, 2))

    # -- state views ------------------------------------------------------------------------
    @property
    def ids(self) -> np.ndarray:
        return self.tracks.ped_id[self._rows]

    @property
    def first_frame(self) -> np.ndarray:
        return self.tracks.first_frame[self._rows]

    def _max_speed(self, rows: np.ndarray) -> np.ndarray:
        if self.config.pref_speed == "robot-speed":
            now = np.hypot(self.vel_mps[:, 0], self.vel_mps[:, 1])
            return np.maximum(now, self.config.min_max_speed_mps)
        return np.maximum(self.tracks.mean_speed_mps[rows], self.config.min_max_speed_mps)

    # -- dynamics ---------------------------------------------------------------------------
    def reset(self, frame: int) -> None:
        """Place the pedestrians recorded at ``frame`` at their recorded state."""
        self.frame = int(frame)
        ids, pos, vel = self._traj.at(self.frame)
        self._rows = self.tracks.rows(ids).astype(np.int64)
        self.pos_m = np.array(pos, dtype=float).reshape(-1, 2)
        self.vel_mps = np.array(vel, dtype=float).reshape(-1, 2)
        if self.config.hold_until_track_end:
            self._remove_arrived()

    def preferred_velocity(self) -> np.ndarray:
        """(n, 2) preferred velocities of the agents present (towards their goals)."""
        delta = self.tracks.goal_m[self._rows] - self.pos_m
        dist = np.hypot(delta[:, 0], delta[:, 1])
        if self.config.pref_speed == "robot-speed":
            speed = np.where(dist < self.config.goal_tol_m, 0.0, self.config.pref_speed_mps)
        else:
            speed = np.minimum(self.tracks.mean_speed_mps[self._rows], dist / self.dt_s)
        scale = np.divide(speed, dist, out=np.zeros_like(dist), where=dist > 1e-9)
        return delta * scale[:, None]

    def step(
        self,
        robot_pos_m: np.ndarray | None,
        robot_vel_mps: np.ndarray | None,
        robot_goal_m: np.ndarray | None = None,
    ) -> None:
        """Advance one frame: one ORCA step, then arrivals and departures.

        Parameters
        ----------
        robot_pos_m : (2,) robot position at the start of the step, or None for no robot.
        robot_vel_mps : (2,) robot velocity during the step (``robot_as="command"``).
        robot_goal_m : (2,) the robot's goal (``robot_as="goal-seeking"``; without it the
            robot agent prefers to stand still).
        """
        c = self.config
        n = self._rows.size
        if n:
            sim = pyrvo.RVOSimulator(
                self.dt_s, c.neighbor_dist_m, c.max_neighbors, c.time_horizon_s,
                c.time_horizon_obst_s, c.radius_m, c.min_max_speed_mps,
            )
            first = 0
            if robot_pos_m is not None and c.robot_as == "goal-seeking":
                # the paper's code adds the robot first: velocity 0, heading for its goal
                pref_r = np.zeros(2)
                if robot_goal_m is not None:
                    delta = np.asarray(robot_goal_m, float) - np.asarray(robot_pos_m, float)
                    dist = float(np.hypot(*delta))
                    if dist >= c.goal_tol_m:
                        pref_r = delta / dist * c.robot_max_speed_mps
                k = sim.add_agent(
                    (float(robot_pos_m[0]), float(robot_pos_m[1])), c.neighbor_dist_m,
                    c.max_neighbors, c.time_horizon_s, c.time_horizon_obst_s, c.robot_radius_m,
                    c.robot_max_speed_mps, (0.0, 0.0),
                )
                sim.set_agent_pref_velocity(k, (float(pref_r[0]), float(pref_r[1])))
                first = 1
            pref = self.preferred_velocity()
            vmax = self._max_speed(self._rows)
            for i in range(n):
                sim.add_agent(
                    (float(self.pos_m[i, 0]), float(self.pos_m[i, 1])), c.neighbor_dist_m,
                    c.max_neighbors, c.time_horizon_s, c.time_horizon_obst_s, c.radius_m,
                    float(vmax[i]), (float(self.vel_mps[i, 0]), float(self.vel_mps[i, 1])),
                )
                sim.set_agent_pref_velocity(first + i, (float(pref[i, 0]), float(pref[i, 1])))
            if robot_pos_m is not None and c.robot_as == "command":
                rv = np.zeros(2) if robot_vel_mps is None else np.asarray(robot_vel_mps, float)
                k = sim.add_agent(
                    (float(robot_pos_m[0]), float(robot_pos_m[1])), c.neighbor_dist_m,
                    c.max_neighbors, c.time_horizon_s, c.time_horizon_obst_s, c.robot_radius_m,
                    max(float(np.hypot(*rv)), 1e-6), (float(rv[0]), float(rv[1])),
                )
                sim.set_agent_pref_velocity(k, (float(rv[0]), float(rv[1])))
            sim.do_step()
            self.pos_m = np.array(
                [sim.get_agent_position(first + i).to_tuple() for i in range(n)])
            self.vel_mps = np.array(
                [sim.get_agent_velocity(first + i).to_tuple() for i in range(n)])
        self.frame += 1
        if c.hold_until_track_end:
            self._add_new()
            self._remove_arrived()
        else:  # the paper's order: departures, then the frame's newcomers
            self._remove_arrived()
            self._add_new()

    def _add_new(self) -> None:
        lo, hi = np.searchsorted(self._first_sorted, [self.frame, self.frame + 1])
        if hi == lo:
            return
        new = self._rows_by_first[lo:hi]
        new = new[~np.isin(new, self._rows)]
        rows = np.r_[self._rows, new].astype(np.int64)
        order = np.argsort(rows, kind="stable")  # keep the agents in id order
        self._rows = rows[order]
        self.pos_m = np.vstack([self.pos_m, self.tracks.first_pos_m[new]])[order]
        self.vel_mps = np.vstack([self.vel_mps, self.tracks.first_vel_mps[new]])[order]

    def _remove_arrived(self) -> None:
        if self._rows.size == 0:
            return
        delta = self.tracks.goal_m[self._rows] - self.pos_m
        leave = np.hypot(delta[:, 0], delta[:, 1]) < self.config.goal_tol_m
        if self.config.hold_until_track_end:
            leave &= self.frame >= self.tracks.last_frame[self._rows]
        if leave.any():
            stay = ~leave
            self._rows = self._rows[stay]
            self.pos_m = self.pos_m[stay]
            self.vel_mps = self.vel_mps[stay]
