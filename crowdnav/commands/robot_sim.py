"""``crowdnav robot-sim --ros2``: the sim field as a ROS 2 robot on DDS (tests, rehearsals).

Publishes ``/scan`` and ``/odom`` at 10 Hz (times ``--speed``), drives the latest ``/cmd_vel``
Twist (none for 0.5 s: the robot stands and the field waits), resets its field to each run's
set-up announced by the agent's ``ros2`` backend (:mod:`planners.agent.robotsim`). Example::

    crowdnav robot-sim --ros2 --ros-domain-id 7 --scenario cross --start-positions 0,1,2 --seed 3

``CYCLONEDDS_URI`` says which network DDS uses; unset, this command uses the loopback-only
config (``planners/ros2/loopback.xml``) so a rehearsal never leaves the machine. ``--port P``
serves ``GET /health`` on 127.0.0.1:P (JSON: trials, ticks, pose), for process supervisors.
Ctrl-C or SIGTERM stops it.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

from crowdnav.errors import CrowdNavError


def _positions(value: str) -> tuple[int, ...]:
    """``"2,0,1"`` -> ``(2, 0, 1)``."""
    try:
        out = tuple(int(v) for v in value.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {value!r}"
                                         ) from None
    if not out:
        raise argparse.ArgumentTypeError("expected one starting position per group")
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ros2", action="store_true", required=True,
                        help="speak ROS 2 over DDS (the only transport; required)")
    parser.add_argument("--ros-domain-id", type=int, default=None,
                        help="ROS 2 domain (default $ROS_DOMAIN_ID, else 0)")
    parser.add_argument("--scenario", default="cross", choices=("cross", "flow"),
                        help="the field before the first announced run (cross)")
    parser.add_argument("--start-positions", type=_positions, default=(0, 1, 2),
                        help="group g starts at position g's index, e.g. 0,1,2 (default)")
    parser.add_argument("--seed", type=int, default=0, help="seed of that field (0)")
    parser.add_argument("--speed", type=float, default=1.0, help="real-time factor (1)")
    parser.add_argument("--rate-hz", type=float, default=10.0, help="publishing rate (10)")
    parser.add_argument("--scan-topic", default="/scan", help="LaserScan topic (/scan)")
    parser.add_argument("--odom-topic", default="/odom", help="Odometry topic (/odom)")
    parser.add_argument("--cmd-topic", default="/cmd_vel", help="Twist topic (/cmd_vel)")
    parser.add_argument("--people-topic", default=None,
                        help="publish the true people as people_msgs/msg/People here")
    parser.add_argument("--port", type=int, default=None,
                        help="serve GET /health on 127.0.0.1:PORT")


def _health_server(port: int, status: Any) -> ThreadingHTTPServer:
    class Handler(BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            found = self.path == "/health"
            body = json.dumps(status() if found else {"detail": "not found"}).encode()
            self.send_response(200 if found else 404)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, format: str, *args: Any) -> None:
            pass

    server = ThreadingHTTPServer(("127.0.0.1", port), Handler)
    threading.Thread(target=server.serve_forever, name="robot-sim-health", daemon=True).start()
    return server


def run(args: argparse.Namespace) -> int:
    from planners.ros2.node import loopback_config_uri

    os.environ.setdefault("CYCLONEDDS_URI", loopback_config_uri())
    from planners.agent.robotsim import RobotSim, RobotSimConfig
    from planners.errors import ConfigError

    domain = (args.ros_domain_id if args.ros_domain_id is not None
              else int(os.environ.get("ROS_DOMAIN_ID") or 0))
    try:
        config = RobotSimConfig(
            domain_id=domain, scenario=args.scenario, start_positions=tuple(args.start_positions),
            seed=args.seed, speed=args.speed, rate_hz=args.rate_hz, scan_topic=args.scan_topic,
            odom_topic=args.odom_topic, cmd_topic=args.cmd_topic, people_topic=args.people_topic)
        sim = RobotSim(config)
    except ConfigError as exc:
        raise CrowdNavError(str(exc)) from None
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.set())
    server = _health_server(args.port, sim.status) if args.port is not None else None
    topics = " ".join(t for t in (config.scan_topic, config.odom_topic, config.cmd_topic,
                                  config.people_topic) if t)
    print(f"crowdnav robot-sim: ROS 2 domain {domain}, topics {topics}, speed "
          f"{config.speed:g}x, CYCLONEDDS_URI={os.environ['CYCLONEDDS_URI']}"
          + (f", health http://127.0.0.1:{args.port}/health" if server else ""), flush=True)
    try:
        sim.run(stop)
    finally:
        if server is not None:
            server.shutdown()
        sim.close()
    print(f"crowdnav robot-sim: stopped after {sim.trials} field resets", flush=True)
    return 0
