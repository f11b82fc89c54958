"""The app's own benchmarks (above :mod:`studyapp`, since they drive its services): the
load test (:mod:`studyapp.benchmarks.loadtest`, ``crowdnav loadtest``) and the telemetry
ingest benchmark (:mod:`studyapp.benchmarks.telemetry`, ``crowdnav bench-telemetry``)."""
