"""``crowdnav train rl``: the crowdattn-rl policy (train, resume, ``--eval``, ``--export``).

``crowdnav train rl --steps N --seed S [--resume] [--out DIR]`` (``--margin-mix``: the
issue-23 crowd mix and margins, docs/rl.md); the options and their
implementation live in :mod:`planners.rl.cli` (also runnable as ``python -m planners.rl.cli``).
"""

from __future__ import annotations

from planners.rl.cli import HELP, add_arguments, run

__all__ = ["HELP", "add_arguments", "run"]
