"""Benchmarks of the product code (not part of it): ``crowdnav speed`` (simulator and LiDAR
rates) and ``crowdnav steptime`` (planner step times). The study app's own benchmarks
(``crowdnav loadtest``, ``crowdnav bench-telemetry``) drive its services, so they sit above it,
in :mod:`studyapp.benchmarks`."""
