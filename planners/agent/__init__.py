"""The onboard planner agent: runs a registered planner at 10 Hz against a robot backend.

See ``docs/robot-link.md`` (the contract with the study app) and ``docs/agent.md``.
"""
