"""Records shared by the simulator, the planners and the benchmark.

Conventions: world frame in metres, x right / y up; times in seconds; headings in radians
counter-clockwise from +x unless a docstring says otherwise; the simulation step is 0.1 s.
Arrays are numpy ``float64``; shapes are given as ``(n, 2)`` etc.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import ClassVar, Literal, Protocol, runtime_checkable

import numpy as np

SCENES: tuple[str, ...] = ("eth", "hotel", "zara1", "zara2", "univ")
TASKS: tuple[str, ...] = ("flow", "cross")
Kinematics = Literal["holonomic", "unicycle"]
Task = Literal["flow", "cross"]
Mode = Literal["offline", "online"]
Perception = Literal["perfect", "lidar"]

MODES: tuple[Mode, ...] = ("offline", "online")
PERCEPTIONS: tuple[Perception, ...] = ("perfect", "lidar")


@dataclass(frozen=True, eq=False)
class Trajectories:
    """Pedestrian tracks of one scene in long format, sorted by (frame, ped_id).

    Attributes
    ----------
    scene : scene name (``eth``, ``hotel``, ``zara1``, ``zara2``, ``univ`` or a synthetic name).
    dt_s : time between consecutive frames (0.1 s after interpolation).
    frame : (N,) int64 frame index on the scene's true time base (time = frame * dt_s).
    ped_id : (N,) int64 pedestrian id.
    pos_m : (N, 2) positions in metres.
    vel_mps : (N, 2) velocities in m/s.
    """

    scene: str
    dt_s: float
    frame: np.ndarray
    ped_id: np.ndarray
    pos_m: np.ndarray
    vel_mps: np.ndarray

    def __post_init__(self) -> None:
        n = self.frame.shape[0]
        if self.ped_id.shape != (n,) or self.pos_m.shape != (n, 2) or self.vel_mps.shape != (n, 2):
            raise ValueError("Trajectories arrays must have shapes (N,), (N,), (N, 2), (N, 2)")

    @property
    def n_frames(self) -> int:
        """One past the last frame index."""
        return int(self.frame.max()) + 1 if self.frame.size else 0

    def at(self, frame: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pedestrians present at ``frame``: ``(ids (n,), pos_m (n, 2), vel_mps (n, 2))``."""
        lo, hi = np.searchsorted(self.frame, [frame, frame + 1])
        return self.ped_id[lo:hi], self.pos_m[lo:hi], self.vel_mps[lo:hi]

    def track(self, ped_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One pedestrian's ``(frames (k,), pos_m (k, 2), vel_mps (k, 2))`` in time order."""
        m = self.ped_id == ped_id
        return self.frame[m], self.pos_m[m], self.vel_mps[m]


@dataclass(frozen=True)
class BenchmarkTrial:
    """One benchmark trial: a robot start/goal over a window of a scene.

    ``start_frame`` is on the scene's true 10 Hz time base (HOTEL corrected to 25 fps).
    ``time_limit_steps`` is in 0.1 s steps (factor x straight-line travel time at v_max).
    """

    trial_id: int
    scene: str
    task: Task
    start_m: tuple[float, float]
    goal_m: tuple[float, float]
    start_frame: int
    time_limit_steps: int
    source: str = "gmpc"


@dataclass(frozen=True, eq=False)
class Observation:
    """What a planner sees at one step.

    Perfect perception fills ``ped_*``; LiDAR perception fills ``scan_*`` and leaves the
    pedestrian arrays empty (shape (0,), (0, 2)). ``scan_vel_mps`` is the velocity of the
    pedestrian each ray hit (the simulator's "true velocity" mode); a real robot leaves it None
    and the perception stage estimates velocities by tracking.

    Attributes
    ----------
    t_s : simulation time since the trial started.
    dt_s : planner step.
    robot_pos_m : (2,) robot position.
    robot_vel_mps : (2,) robot velocity.
    robot_heading_rad : heading, counter-clockwise from +x.
    goal_m : (2,) goal position.
    ped_ids : (n,) int64 ids of visible pedestrians (perfect perception).
    ped_pos_m : (n, 2).
    ped_vel_mps : (n, 2).
    scan_m : (M, 2) world points of a 2D scan, or None.
    scan_vel_mps : (M, 2) per-point velocity (simulation only), or None.
    scene : scene name (planners use per-scene parameters, e.g. UNIV's grouping).
    """

    t_s: float
    dt_s: float
    robot_pos_m: np.ndarray
    robot_vel_mps: np.ndarray
    robot_heading_rad: float
    goal_m: np.ndarray
    ped_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    ped_pos_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    ped_vel_mps: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    scan_m: np.ndarray | None = None
    scan_vel_mps: np.ndarray | None = None
    scene: str = ""


@dataclass(frozen=True)
class HolonomicAction:
    """A holonomic velocity command: ``(vx_mps, vy_mps)`` in the world frame."""

    vx_mps: float
    vy_mps: float
    kind: ClassVar[Kinematics] = "holonomic"

    def __post_init__(self) -> None:
        object.__setattr__(self, "vx_mps", float(self.vx_mps))
        object.__setattr__(self, "vy_mps", float(self.vy_mps))


@dataclass(frozen=True)
class UnicycleAction:
    """A differential-drive command: forward speed ``v_mps`` and yaw rate ``omega_radps``."""

    v_mps: float
    omega_radps: float
    kind: ClassVar[Kinematics] = "unicycle"

    def __post_init__(self) -> None:
        object.__setattr__(self, "v_mps", float(self.v_mps))
        object.__setattr__(self, "omega_radps", float(self.omega_radps))


Action = HolonomicAction | UnicycleAction
"""A velocity command of either kind; ``action.kind`` says which."""


STAGES: tuple[str, ...] = ("perception", "grouping", "representation", "prediction", "mpc")


@dataclass(frozen=True)
class PlanResult:
    """A planner's answer for one step: the command and seconds spent per stage.

    ``timings_s`` keys are a subset of :data:`STAGES`; their sum is the step's planner time.
    """

    action: Action
    timings_s: dict[str, float] = field(default_factory=dict)

    @property
    def total_s(self) -> float:
        return float(sum(self.timings_s.values()))


@runtime_checkable
class Planner(Protocol):
    """The one interface every planner implements (built by ``planners.registry.make_planner``).

    ``reset`` is called once per trial before the first ``act``; a planner keeps whatever
    history it needs (e.g. 8 past steps for prediction) between calls.
    """

    name: str
    kinematics: Kinematics

    def reset(self, *, scene: str, goal_m: np.ndarray, dt_s: float) -> None: ...

    def act(self, obs: Observation) -> PlanResult: ...


@runtime_checkable
class ReportsEpisodeMetrics(Protocol):
    """A planner with per-trial numbers of its own (e.g. a shield's intervention rate):
    ``episode_metrics()``, read once after a trial's last step, gives column name -> value;
    the benchmark adds them to the trial's row (planners without them have no such columns)."""

    def episode_metrics(self) -> dict[str, float]: ...


class Outcome(enum.Enum):
    """How a trial ended."""

    RUNNING = "running"
    SUCCESS = "success"
    COLLISION = "collision"
    TIMEOUT = "timeout"
