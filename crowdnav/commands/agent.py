"""``crowdnav agent``: the onboard planner agent (uvicorn, 127.0.0.1:8100 by default).

Flags override the ``CROWDNAV_AGENT_*`` environment; the token comes from ``--token`` or
``CROWDNAV_AGENT_TOKEN``. Example: ``crowdnav agent --robot sim --port 8100 --token T``; a ROS 2
robot over DDS: ``crowdnav agent --robot ros2 --ros-domain-id 7 --field 0,0,10,9 --token T``
(the DDS network from ``CYCLONEDDS_URI``; docs/robot-link.md).
"""

from __future__ import annotations

import argparse
import math

from pydantic import ValidationError

from crowdnav.errors import CrowdNavError
from planners.agent.settings import AgentSettings

_FLAGS: dict[str, str] = {
    "robot": "robot", "host": "host", "port": "port", "token": "token", "bag": "bag_path",
    "spool": "spool_path", "heartbeat_timeout_s": "heartbeat_timeout_s",
    "step_deadline_ms": "step_deadline_ms", "control_rate_hz": "control_rate_hz",
    "goal_radius_m": "goal_radius_m", "speed": "speed", "foxglove_port": "foxglove_port",
    "scan_topic": "scan_topic", "odom_topic": "odom_topic", "cmd_topic": "cmd_topic",
    "people_topic": "people_topic", "ros_domain_id": "ros_domain_id", "field": "field",
    "sim_camera": "sim_camera",
}


def field_box(value: str) -> tuple[float, float, float, float]:
    """``"X0,Y0,X1,Y1"`` (metres, odom frame) with X0 < X1 and Y0 < Y1."""
    try:
        box = tuple(float(v) for v in value.split(","))
    except ValueError:
        box = ()
    if len(box) != 4 or not all(math.isfinite(v) for v in box):
        raise argparse.ArgumentTypeError(
            f"expected X0,Y0,X1,Y1 (four numbers in metres), got {value!r}")
    x0, y0, x1, y1 = box
    if not (x0 < x1 and y0 < y1):
        raise argparse.ArgumentTypeError(f"{value!r}: need X0 < X1 and Y0 < Y1")
    return x0, y0, x1, y1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", choices=("sim", "bag", "ros2"),
                        help="robot backend: sim, bag (replay), ros2 (a ROS 2 robot over DDS); "
                        "default sim")
    parser.add_argument("--host", help="bind address (default 127.0.0.1)")
    parser.add_argument("--port", type=int, help="port (default 8100)")
    parser.add_argument("--token", help="the robot's bearer token ($CROWDNAV_AGENT_TOKEN)")
    parser.add_argument("--bag", help="ROS 2 bag to replay (--robot bag)")
    parser.add_argument("--spool", help="telemetry spool file (default out/agent/spool.sqlite)")
    parser.add_argument("--heartbeat-timeout-s", type=float, help="link-lost timeout (1.0)")
    parser.add_argument("--step-deadline-ms", type=float, help="planner step deadline (100)")
    parser.add_argument("--control-rate-hz", type=float, help="control rate (10)")
    parser.add_argument("--goal-radius-m", type=float, help="goal radius (0.5)")
    parser.add_argument("--speed", type=float,
                        help="real-time factor of the control loop (1; e.g. 4 for sim rehearsals)")
    parser.add_argument("--foxglove-port", type=int,
                        help="serve the live trial to Foxglove on ws://HOST:PORT (0: off)")
    parser.add_argument("--sim-camera", action="store_true", default=None,
                        help="--robot sim: people also from a simulated camera tracker (90 deg "
                        "field of view, noise, dropouts, id switches; planners.camera."
                        "FIELD_CAMERA), which planners on tracked people (crowdattn-rl) run on")
    ros = parser.add_argument_group("ROS 2 robot (--robot ros2; DDS network: $CYCLONEDDS_URI)")
    ros.add_argument("--scan-topic", help="sensor_msgs/msg/LaserScan in the base frame (/scan)")
    ros.add_argument("--odom-topic", help="nav_msgs/msg/Odometry (/odom)")
    ros.add_argument("--cmd-topic", help="geometry_msgs/msg/Twist published (/cmd_vel)")
    ros.add_argument("--people-topic",
                     help="people_msgs/msg/People of a people tracker (default none: people "
                     "are tracked from the scan)")
    ros.add_argument("--ros-domain-id", type=int, help="ROS 2 domain ($ROS_DOMAIN_ID, else 0)")
    parser.add_argument("--field", type=field_box, metavar="X0,Y0,X1,Y1",
                        help="the study area in the odom frame, metres (0,0,10,9): goals "
                        "outside are refused")
    parser.add_argument("--log-level", default="warning", help="uvicorn log level")


def build_settings(args: argparse.Namespace) -> AgentSettings:
    """``AgentSettings`` from the environment with the given flags on top."""
    given = {field: getattr(args, flag) for flag, field in _FLAGS.items()
             if getattr(args, flag, None) is not None}
    try:
        return AgentSettings(**given)
    except ValidationError as exc:
        problems = "; ".join(f"{'.'.join(map(str, e['loc'])) or 'settings'}: {e['msg']}"
                             for e in exc.errors())
        raise CrowdNavError(f"agent settings: {problems}") from None


def run(args: argparse.Namespace) -> int:
    import uvicorn

    from planners.agent.app import create_agent_app
    from planners.agent.backends import make_backend

    settings = build_settings(args)
    if settings.robot == "bag" and settings.bag_path is not None:
        from planners.agent.backends.bag import read_bag

        read_bag(settings.bag_path)  # a bad bag fails here, with its path and topic
    app = create_agent_app(settings, make_backend)
    print(f"crowdnav agent: robot {settings.robot} on http://{settings.host}:{settings.port}",
          flush=True)
    if settings.foxglove_port:
        print(f"  Foxglove live view: ws://{settings.host}:{settings.foxglove_port}", flush=True)
    uvicorn.run(app, host=settings.host, port=settings.port, log_level=args.log_level)
    return 0
