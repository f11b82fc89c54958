"""``crowdnav agent``: the onboard planner agent (uvicorn, 127.0.0.1:8100 by default).

Flags override the ``CROWDNAV_AGENT_*`` environment; the token comes from ``--token`` or
``CROWDNAV_AGENT_TOKEN``. Example: ``crowdnav agent --robot sim --port 8100 --token T``.
"""

from __future__ import annotations

import argparse

from pydantic import ValidationError

from crowdnav.errors import CrowdNavError
from planners.agent.settings import AgentSettings

_FLAGS: dict[str, str] = {
    "robot": "robot", "host": "host", "port": "port", "token": "token", "bag": "bag_path",
    "spool": "spool_path", "heartbeat_timeout_s": "heartbeat_timeout_s",
    "step_deadline_ms": "step_deadline_ms", "control_rate_hz": "control_rate_hz",
    "goal_radius_m": "goal_radius_m", "speed": "speed", "foxglove_port": "foxglove_port",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", choices=("sim", "bag"), help="robot backend (default sim)")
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
