"""``crowdnav field-eval``: planners in the agent's sim field, every order of the groups.

``crowdnav field-eval --planner crowdattn-rl --camera --seeds 3 --out out/field-eval`` runs
each planner in Cross and Flow, each of the 6 assignments of the three groups to the starting
positions, ``--seeds`` seeds each, through the field robot's own agent code (the matching
simulation's field part, :func:`analysis.matching.run_matching` without its benchmark part);
``--camera`` gives the sim robot the simulated camera tracker
(:data:`planners.camera.FIELD_CAMERA`), which crowdattn-rl then runs on. It writes
``OUT/field/trials.parquet`` (one :class:`~analysis.matching.FieldRun` per run) and
``OUT/field_drive.csv`` (:func:`analysis.matching.field_drive_table`), prints the latter and
exits 1 when a planner misses issue 23's field-drive bars (every run at the goal, MinD to the
true people >= 0.5 m, step p95 <= 10 ms). A rerun into the same folder resumes.
"""

from __future__ import annotations

import argparse
import itertools
from typing import Any

from crowdnav.errors import CrowdNavError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--planner", action="append", required=True,
                        help="a registered planner (repeat for more)")
    parser.add_argument("--scenario", action="append", choices=("cross", "flow"),
                        help="field scenario (repeat; default both)")
    parser.add_argument("--seeds", type=int, default=3, help="seeds per order (3)")
    parser.add_argument("--camera", action="store_true",
                        help="people from the simulated camera tracker (FIELD_CAMERA)")
    parser.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                        help="a planner config override for every run (repeat), e.g. "
                        "checkpoint=out/rl-field/best_val.pt; VALUE is JSON where it parses")
    parser.add_argument("--base-seed", type=int, default=0, help="seed of every run's seed (0)")
    parser.add_argument("--time-limit-s", type=float, default=60.0, help="per run (60)")
    parser.add_argument("--out", default="out/field-eval", help="folder (out/field-eval)")


def _param(text: str) -> tuple[str, Any]:
    from analysis.bench.config import parse_value  # the benchmark's --sweep value rule

    key, sep, value = text.partition("=")
    if not sep or not key:
        raise CrowdNavError(f"--param {text!r}: expected KEY=VALUE")
    return key, parse_value(value)


def run(args: argparse.Namespace) -> int:
    from analysis.matching import MatchingConfig, field_drive_table, run_matching
    from planners.agent.field import FIELD

    scenarios = tuple(args.scenario or ("cross", "flow"))
    orders = {s: tuple(itertools.permutations(range(len(FIELD.starts(s))))) for s in scenarios}
    config = MatchingConfig(
        planners=tuple(args.planner), scenarios=scenarios, out=args.out, seeds=args.seeds,
        bench_per_scenario=0, base_seed=args.base_seed, time_limit_s=args.time_limit_s,
        assignments=orders, camera=args.camera,
        params=dict(_param(p) for p in args.param) or None)
    result = run_matching(config, progress=True)
    table = field_drive_table(result.field)
    table.to_csv(config.out_dir / "field_drive.csv", index=False)
    people = "camera tracker" if args.camera else "scan tracker"
    print(f"people from the {people}; {config.out_dir / 'field' / 'trials.parquet'}")
    print(table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    return 0 if bool(table["passes"].all()) else 1
