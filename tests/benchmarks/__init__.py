"""Speed comparisons against the test oracles, run as commands (``python -m
tests.benchmarks.<name>``), never collected as tests: a benchmark prints, it does not assert."""
