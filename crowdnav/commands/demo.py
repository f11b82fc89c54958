"""``crowdnav demo``: the platform on one machine (the main job).

Starts the study app (``crowdnav serve``) and a simulated robot's planner agent (``crowdnav
agent --robot sim``) as two processes on 127.0.0.1, on a fresh SQLite file with the demo study
(the paper's design, 6 simulated participants, the robot configured with a generated token),
and prints the console URL and the login; Ctrl-C or SIGTERM stops both. ``--auto`` runs every
trial of the schedule headless through the agent, the simulated participants rate each block,
and the study's export bundle, one trial CSV and one MCAP bag are written to ``--out``
(:mod:`crowdnav.platform`). ``--ros2``: the agent runs ``--robot ros2`` against the sim field
as a ROS 2 robot on loopback-only DDS (``crowdnav robot-sim --ros2``, a third process), the
real robot's path rehearsed on one machine. The benchmark demo is ``crowdnav bench demo``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from crowdnav.platform import DemoConfig, run_demo

#: sim real-time factor of ``--auto`` when ``--speed`` is not given
AUTO_SPEED = 4.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--port", type=int, default=8000, help="study app port (8000)")
    parser.add_argument("--agent-port", type=int, default=8100, help="agent port (8100)")
    parser.add_argument("--db", type=Path, default=None,
                        help="SQLite file, made fresh (default OUT/demo.sqlite)")
    parser.add_argument("--out", type=Path, default=Path("out/demo"),
                        help="output folder: database, logs, exports (out/demo)")
    parser.add_argument("--seed", type=int, default=0,
                        help="counterbalancing and simulated ratings seed (0)")
    parser.add_argument("--auto", action="store_true",
                        help="run the whole study headless, then write the exports")
    parser.add_argument("--speed", type=float, default=None,
                        help=f"sim real-time factor (default 1; {AUTO_SPEED:g} with --auto)")
    parser.add_argument("--trials", type=int, default=None,
                        help="--auto: stop after this many trials (default: all)")
    parser.add_argument("--ros2", action="store_true",
                        help="the agent drives a ROS 2 robot over DDS: the sim field as "
                        "`crowdnav robot-sim --ros2` (loopback only; $ROS_DOMAIN_ID, else 0)")
    parser.add_argument("--step-deadline-ms", type=float, default=None,
                        help="the agent's planner step deadline (default its 100 ms; a loaded "
                        "machine may need more)")


def run(args: argparse.Namespace) -> int:
    speed = args.speed if args.speed is not None else (AUTO_SPEED if args.auto else 1.0)
    return run_demo(DemoConfig(port=args.port, agent_port=args.agent_port, db_path=args.db,
                               out_dir=args.out, seed=args.seed, auto=args.auto, speed=speed,
                               max_trials=args.trials, step_deadline_ms=args.step_deadline_ms,
                               ros2=args.ros2))
