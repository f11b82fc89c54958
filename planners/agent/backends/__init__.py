"""Robot backends of the planner agent: ``sim`` (simulated field), ``bag`` (ROS 2 replay) and
``ros2`` (a ROS 2 robot over DDS)."""

from __future__ import annotations

from planners.agent.backends.base import RobotBackend
from planners.agent.settings import AgentSettings

__all__ = ["BACKENDS", "make_backend"]

BACKENDS: tuple[str, ...] = ("sim", "bag", "ros2")


def make_backend(settings: AgentSettings) -> RobotBackend:
    """The backend ``settings.robot`` names (the default ``backend_factory``)."""
    if settings.robot == "bag":
        from planners.agent.backends.bag import BagBackend

        assert settings.bag_path is not None  # AgentSettings checks it
        return BagBackend(settings.bag_path)
    if settings.robot == "ros2":
        from planners.agent.backends.ros2 import Ros2Backend

        return Ros2Backend(settings)
    from planners.agent.backends.sim import SimBackend, SimRobotConfig
    from planners.camera import FIELD_CAMERA

    return SimBackend(SimRobotConfig(v_max_mps=settings.v_max_mps,
                                     omega_max_radps=settings.omega_max_radps,
                                     camera=FIELD_CAMERA if settings.sim_camera else None))
