"""The simulation benchmark grid: planners x modes x perceptions x trials -> one Parquet table.

A :class:`BenchConfig` names the grid; :func:`expand_jobs` turns it into :class:`Job` records
(one per planner x mode x perception x trial, leaving out the perceptions a planner is not run
in) and :func:`run_bench` runs them, in-process (``workers=1``) or in worker processes, with a
progress bar.

Resumable: every finished job is stored at once as its own part file
``DIR/rows/<key>.parquet`` (written to a temporary name, then renamed), so a crash loses at most
the jobs in flight; a rerun into the same ``DIR`` skips every job whose part exists. At the end
the parts of the requested grid are consolidated into ``DIR/trials.parquet``, one row per
planner x setting x trial with every metric, the trial's fields, the setting, the planner's
resolved config (JSON), the job's seed and the code version.

The job key hashes everything the result depends on (planner and its resolved config, mode,
perception, trial, time factor, seed) except the code version. Each job's seed is derived from
``(seed, scene, trial_id)`` alone, so results do not depend on the number of workers or on
which other jobs share the run; all planners see the same seed on the same trial.
"""

from __future__ import annotations

from analysis.bench.config import (
    ALL_SCENES,
    SYNTHETIC_SCENES,
    TRIAL_SOURCES,
    BenchConfig,
    check_data,
)
from analysis.bench.jobs import (
    Job,
    code_version,
    expand_jobs,
    job_seed,
    load_trials,
    plan_jobs,
    planner_config_json,
    select_trials,
)
from analysis.bench.runner import BenchResult, run_bench, run_job, trial_fields
from analysis.bench.store import (
    ROWS_DIR,
    TRIALS_FILE,
    consolidate,
    done_keys,
    part_path,
    rows_dir,
    write_part,
)
from analysis.errors import BenchConfigError, BenchJobError

__all__ = [
    "ALL_SCENES", "ROWS_DIR", "SYNTHETIC_SCENES", "TRIALS_FILE", "TRIAL_SOURCES", "BenchConfig",
    "BenchConfigError", "BenchJobError", "BenchResult", "Job", "check_data", "code_version",
    "consolidate", "done_keys", "expand_jobs", "job_seed", "load_trials", "part_path",
    "plan_jobs", "planner_config_json", "rows_dir", "run_bench", "run_job", "select_trials",
    "trial_fields", "write_part",
]
