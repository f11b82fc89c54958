"""The ``crowdnav`` subcommands: one module ``crowdnav.commands.<name>`` per subcommand.

Each module provides ``add_arguments(parser: argparse.ArgumentParser) -> None`` and
``run(args: argparse.Namespace) -> int`` and nothing else of substance: it turns the flags into
the product's typed configuration and calls the product module that holds the logic
(``analysis.bench``, ``analysis.benchmarks.*``, ``planners.sgan``, ``studyapp.*``). A new
subcommand is a new module here plus one line in :data:`COMMANDS`.
"""

from __future__ import annotations

# name -> one-line help; the module is crowdnav.commands.<name> (imported only when used)
COMMANDS: dict[str, str] = {
    "demo": "the main job: the study app and a sim robot agent, the demo study (--auto: run it)",
    "bench": "run the simulation benchmark grid (bench demo: the short synthetic demo)",
    "speed": "benchmark: simulator steps/s and LiDAR scans/s",
    "steptime": "benchmark: per-planner step time with stage breakdown",
    "train": "train the project's own models (predictor, ...)",
    "serve": "run the study app (uvicorn on 127.0.0.1:8000)",
    "db": "database migrations (crowdnav db upgrade)",
    "audit": "audit log tools (crowdnav audit verify)",
    "loadtest": "benchmark: concurrent rating submissions to a real uvicorn",
    "bench-telemetry": "benchmark: robot telemetry batches ingested per second (real uvicorn)",
    "bench-executors": "benchmark: one grid on local processes vs a local Dask cluster",
    "agent": "the onboard planner agent (crowdnav agent --robot sim --port 8100)",
    "robot-sim": "the sim field as a ROS 2 robot on DDS (robot-sim --ros2; tests, rehearsals)",
    "report": "HTML reports: report bench DIR, report study|power|prereg --db URL --study ID",
    "field-eval": "benchmark: planners in the agent's sim field, Cross and Flow x 6 orders "
                  "(--camera: people from the simulated camera tracker)",
    "simjob": "the study app's matching-simulation worker (simjob run JOB_ID)",
    "bag": "ROS 2 bags of robot runs (bag export --run PK --distro humble|jazzy)",
}


def module_name(command: str) -> str:
    """The module that implements ``command``."""
    return f"{__name__}.{command.replace('-', '_')}"
