"""Benchmarks of the product code (not part of it): ``crowdnav speed`` (simulator and LiDAR
rates), ``crowdnav steptime`` (planner step times) and ``crowdnav loadtest`` (the study app's
rating submissions under load, against a real uvicorn)."""
