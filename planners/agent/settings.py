"""``AgentSettings``: the planner agent's settings (environment ``CROWDNAV_AGENT_*``, or flags).

Validated when built; passed in (``create_agent_app(settings, backend_factory)``), never a
module global.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

__all__ = ["AgentSettings"]


class AgentSettings(BaseSettings):
    """Settings of ``crowdnav agent``.

    Attributes
    ----------
    robot : backend (``sim``, ``bag`` or ``ros2``: a ROS 2 robot over DDS, docs/robot-link.md).
    host, port : where the HTTP API listens (127.0.0.1 unless told otherwise).
    token : the robot's bearer token (the same string is in the study's robot settings).
    heartbeat_timeout_s : no heartbeat for this long -> zero velocity, run paused "link lost".
    step_deadline_ms : a planner step longer than this fails the run.
    control_rate_hz : control-loop rate (10 Hz).
    realtime : pace the loop by the wall clock; False steps as fast as the planner allows
        (rehearsals and tests on the simulator; the safety watchdog still uses wall time, and
        a paused run is paced by the wall clock all the same).
    speed : real-time factor of a ``realtime`` loop: a step every ``1 / (control_rate_hz *
        speed)`` wall seconds (``sim`` rehearsals faster than real time, e.g. ``crowdnav demo
        --auto --speed 4``; the run's clock ``t_s`` still advances one control period a step,
        the heartbeat watchdog and a paused run stay on the wall clock). 1 on a robot.
    goal_radius_m : the goal counts as reached within this distance of the robot's centre
        (0.5 m: the field robot stops at its goal, not 1 m before it as in the benchmark).
    collision_dist_m : a robot-person centre distance below this is a collision (sim only).
    v_max_mps, omega_max_radps : the robot's limits (0.8 m/s, 45 deg/s).
    unicycle_planners : planners told the robot is a differential drive, built with
        ``kinematics="unicycle"`` at ``v_max_mps`` / ``omega_max_radps`` (edge-mpc's unicycle
        rollouts, as in the paper; crowdattn-rl's policy, trained on both drives); the others
        keep their registered kinematics and a holonomic output is turned into (v, omega)
        (:mod:`planners.agent.drive`).
    spool_path : the SQLite telemetry spool.
    telemetry_batch_s : samples are sent in batches of this many seconds (0.2 s: the console's
        live view moves at >= 5 Hz).
    telemetry_timeout_s : HTTP timeout of one telemetry post.
    retry_max_s : longest back-off between telemetry retries.
    bag_path : the ROS 2 bag the ``bag`` backend replays.
    scan_record_points : a recorded scan is downsampled to at most this many points.
    field : the study area ``(x0, y0, x1, y1)`` in metres, in the robot's odometry frame
        (``--field``; the sim field 0,0,10,9): goals outside it are refused (422 ``goal``),
        and the geofence stops a robot that leaves it (run ``left_field``).
    scan_topic, odom_topic, cmd_topic, people_topic : the ROS 2 topics of the ``ros2``
        backend (``people_topic`` None: people are tracked from the scan).
    sim_camera : the ``sim`` robot also has a simulated camera tracker
        (:data:`planners.camera.FIELD_CAMERA`, ``--sim-camera``): planners on tracked people
        (crowdattn-rl) get its people, as on the field robot, instead of the scan clusters'.
    rl_checkpoint : the crowdattn-rl policy the robot runs (a run's ``params.checkpoint``
        overrides it); None: the committed field-drive policy
        (``planners/checkpoints/crowdattn_rl_field.pt``: differential drive, camera tracker;
        issue 23 item 6).
    ros_domain_id : the ROS 2 domain (default ``ROS_DOMAIN_ID``, else 0).
    sensor_timeout_s : ``/scan`` or ``/odom`` older than this pauses a run with the reason.
    stuck_after_s : a run that gets no closer to its goal (by ``stuck_progress_m``) for this
        long ends ``stuck``.
    stuck_progress_m : the progress that counts (m).
    paused_timeout_s : a run paused this long (wall clock) ends ``timeout``.
    foxglove_port : the live trial for Foxglove on ``ws://host:foxglove_port``
        (:mod:`planners.agent.foxglove_live`, ``--foxglove-port``); 0 (default): off.
    """

    model_config = SettingsConfigDict(env_prefix="CROWDNAV_AGENT_", frozen=True,
                                      extra="forbid")

    robot: Literal["sim", "bag", "ros2"] = "sim"
    host: str = "127.0.0.1"
    port: int = Field(8100, ge=0, le=65535)
    token: SecretStr = Field(min_length=1)
    heartbeat_timeout_s: float = Field(1.0, gt=0)
    step_deadline_ms: float = Field(100.0, gt=0)
    control_rate_hz: float = Field(10.0, gt=0, le=100)
    realtime: bool = True
    speed: float = Field(1.0, gt=0, le=20)
    goal_radius_m: float = Field(0.5, gt=0)
    collision_dist_m: float = Field(0.5, gt=0)
    v_max_mps: float = Field(0.8, gt=0)
    omega_max_radps: float = Field(math.radians(45.0), gt=0)
    unicycle_planners: tuple[str, ...] = ("edge-mpc", "crowdattn-rl")
    spool_path: Path = Path("out/agent/spool.sqlite")
    telemetry_batch_s: float = Field(0.2, gt=0)
    telemetry_timeout_s: float = Field(5.0, gt=0)
    retry_max_s: float = Field(5.0, gt=0)
    bag_path: Path | None = None
    scan_record_points: int = Field(180, ge=1)
    field: tuple[float, float, float, float] = (0.0, 0.0, 10.0, 9.0)
    scan_topic: str = "/scan"
    odom_topic: str = "/odom"
    cmd_topic: str = "/cmd_vel"
    people_topic: str | None = None
    sim_camera: bool = False
    rl_checkpoint: Path | None = None
    ros_domain_id: int = Field(default_factory=lambda: int(os.environ.get("ROS_DOMAIN_ID") or 0),
                               ge=0, le=232)
    sensor_timeout_s: float = Field(0.5, gt=0)
    stuck_after_s: float = Field(15.0, gt=0)
    stuck_progress_m: float = Field(0.3, gt=0)
    paused_timeout_s: float = Field(120.0, gt=0)
    foxglove_port: int = Field(0, ge=0, le=65535)

    @model_validator(mode="after")
    def _bag_needs_a_path(self) -> AgentSettings:
        if self.robot == "bag" and self.bag_path is None:
            raise ValueError("robot 'bag' needs bag_path (--bag PATH)")
        return self

    @model_validator(mode="after")
    def _field_is_a_box(self) -> AgentSettings:
        x0, y0, x1, y1 = self.field
        if not (x0 < x1 and y0 < y1) or not all(math.isfinite(v) for v in self.field):
            raise ValueError(f"field {list(self.field)} must be X0,Y0,X1,Y1 with X0 < X1, Y0 < Y1")
        return self

    def field_contains(self, xy: tuple[float, float] | list[float]) -> bool:
        """Whether the point ``(x, y)`` (m, odom frame) lies inside ``field`` (edges included)."""
        x0, y0, x1, y1 = self.field
        return x0 <= float(xy[0]) <= x1 and y0 <= float(xy[1]) <= y1

    @property
    def dt_s(self) -> float:
        """Control period, seconds."""
        return 1.0 / self.control_rate_hz

    @property
    def batch_steps(self) -> int:
        """Control steps per telemetry batch (at least 1)."""
        return max(1, round(self.telemetry_batch_s * self.control_rate_hz))
