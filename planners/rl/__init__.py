"""crowdattn-rl: the attention-based RL crowd-navigation policy of REFERENCE section 1.7.

Modules: :mod:`.features` (what the policy sees), :mod:`.reward`, :mod:`.env` (the vectorised
ORCA training crowd), :mod:`.policy` (the torch network), :mod:`.ppo` (the PPO update),
:mod:`.train` (training loop, checkpoints, curves, evaluation) and :mod:`.planner` (the
registered :class:`~planners.types.Planner`). Design notes: ``docs/rl.md``.
"""
