"""Everything the robot runs: perception, grouping, representations, prediction, MPC, RL.

The simulator that the benchmark drives lives in :mod:`planners.sim`.
"""
