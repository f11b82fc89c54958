"""Options of the composed MPC planner (:class:`PipelineConfig`) and the per-scene egg size.

The stages a planner is made of are not options: they are the typed factories of its
:class:`planners.stages.PipelineStages`. What is here are the numbers those stages are built
with, with the paper's defaults.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from planners.errors import ConfigError
from planners.mpc import ArcTurn, MpcConfig
from planners.types import Kinematics

UNIV_SIZE_CONST = 0.25
DEFAULT_SIZE_CONST = 0.35


def size_const_for(scene: str) -> float:
    """The egg size constant of ``scene`` (UNIV 0.25, every other scene 0.35)."""
    return UNIV_SIZE_CONST if scene.lower() == "univ" else DEFAULT_SIZE_CONST


@dataclass(frozen=True)
class PipelineConfig:
    """The numbers a :class:`planners.pipeline.PipelinePlanner` is built with (paper defaults).

    Attributes
    ----------
    kinematics, v_max_mps, omega_max_radps, horizon, arc_turn, clearance_m : the MPC
        (:class:`MpcConfig`).
    n_egg_points : boundary points per egg (20).
    edge_offset_m : depth of the pentagon behind the visible edge (1.0 m).
    edge_guard_m : edge-MPC (guarded): entities within this of the robot add their eggs to
        the obstacle set, besides the key members (1.5 m).
    edge_hysteresis_m : edge-MPC (guarded): last step's closest member of a group stays the
        closest while at most this much further than the nearest member (0.3 m).
    lidar_egg_offset_m : egg shrink for scan points (0.5 m).
    edge_guard_lidar_offset_m : edge-MPC (guarded) with LiDAR: egg shrink of the guarded scan
        points' eggs; None: ``lidar_egg_offset_m`` (the same eggs as the pentagons' members).
    edge_lidar_filter : edge-MPC (guarded) with LiDAR: the guarded scan points go through the
        first-step safety filter too, at the centre of the person behind each (False).
        Both options remove most of edge-MPC's LiDAR collisions on the trials where it
        collides, but on all 732 benchmark trials they cost more than they save (SR 0.935 ->
        0.899 offline, time-outs 5 -> 57; docs/fidelity.md), so they stay off.
    size_const : egg size constant; None = per scene (UNIV 0.25, else 0.35).
    scan_velocity_mode : ``true`` (simulator velocities) or ``tracking``.
    scan_max_cluster_m : scan clusters with a larger bounding-box diagonal are dropped as
        static obstacles. Unlimited by default: the simulator has no walls, and a crowd of
        pedestrians walking shoulder to shoulder chains into one long cluster (DBSCAN eps
        0.5 m) that a finite limit would drop, hiding the nearest people (a real robot needs
        a limit, e.g. 3 m).
    scan_person_radius_m, scan_person_eps_m, scan_person_min_points : the people in the scan
        (perception ``scan-people``, edge-mpc's LiDAR default;
        :class:`planners.perception.ScanPeoplePerception`): the bodies' radius (0.5 m, the
        simulator's circles), the DBSCAN radius of one body's points (0.15 m) and the fewest
        points of a body (3); ``scan_person_split``: a cluster wider than a body is cut by
        its chord (``chord``) or its bearing span (``bearing``).
    history_gate_m : nearest-match gate of the scan-point track ids (0.5 m).
    sgan_options : keyword options of ``planners.sgan.predictor.make_sgan_predictor``.
    """

    kinematics: Kinematics = "holonomic"
    v_max_mps: float = 1.75
    omega_max_radps: float = math.pi / 4
    horizon: int = 8
    arc_turn: ArcTurn = "shared-radius"
    clearance_m: float = 0.6
    n_egg_points: int = 20
    edge_offset_m: float = 1.0
    edge_guard_m: float = 1.5
    edge_hysteresis_m: float = 0.3
    lidar_egg_offset_m: float = 0.5
    edge_guard_lidar_offset_m: float | None = None
    edge_lidar_filter: bool = False
    size_const: float | None = None
    scan_velocity_mode: Literal["true", "tracking"] = "true"
    scan_max_cluster_m: float = math.inf
    scan_person_radius_m: float = 0.5
    scan_person_eps_m: float = 0.15
    scan_person_min_points: int = 3
    scan_person_split: Literal["chord", "bearing"] = "chord"
    history_gate_m: float = 0.5
    sgan_options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.n_egg_points < 3 or min(self.edge_offset_m, self.lidar_egg_offset_m,
                                        self.edge_guard_m, self.edge_hysteresis_m) < 0:
            raise ConfigError("need n_egg_points >= 3 and non-negative offsets")
        if self.edge_guard_lidar_offset_m is not None and not self.edge_guard_lidar_offset_m >= 0:
            raise ConfigError("edge_guard_lidar_offset_m must be >= 0, got "
                              f"{self.edge_guard_lidar_offset_m}")
        if self.size_const is not None and not self.size_const > 0:
            raise ConfigError(f"size_const must be positive, got {self.size_const}")
        if not self.scan_max_cluster_m > 0:
            raise ConfigError(f"scan_max_cluster_m must be positive, got {self.scan_max_cluster_m}")
        if not (self.scan_person_radius_m > 0 and self.scan_person_eps_m > 0
                and self.scan_person_min_points >= 1
                and self.scan_person_split in ("chord", "bearing")):
            raise ConfigError("scan_person_radius_m and scan_person_eps_m must be positive and "
                              "scan_person_min_points >= 1")
        if not self.history_gate_m > 0:
            raise ConfigError(f"history_gate_m must be positive, got {self.history_gate_m}")
        self.mpc_config()  # validates the MPC options

    def mpc_config(self, dt_s: float = 0.1) -> MpcConfig:
        """The controller's options at planner step ``dt_s``."""
        return MpcConfig(
            kinematics=self.kinematics,
            v_max_mps=self.v_max_mps,
            omega_max_radps=self.omega_max_radps,
            horizon=self.horizon,
            dt_s=dt_s,
            arc_turn=self.arc_turn,
            clearance_m=self.clearance_m,
        )

    def size_const_of(self, scene: str) -> float:
        """The egg size constant used in ``scene`` (the override, else the scene's)."""
        return self.size_const if self.size_const is not None else size_const_for(scene)
