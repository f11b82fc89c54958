"""Pieces of ``crowdnav bench-telemetry`` (the benchmark itself is a command, not a test)."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.errors import AnalysisError
from studyapp.benchmarks.telemetry import Payloads, window_rates
from studyapp.models.robot import TelemetryBatchIn
from studyapp.services.telemetry import parse_batch


def test_window_rates_by_hand() -> None:
    # cumulative acknowledged samples: 100 by 4 s, 300 by 9 s, 350 by 12 s, 950 by 19.5 s
    marks = [(4.0, 100), (9.0, 300), (12.0, 350), (19.5, 950), (21.0, 1000)]
    # windows [0, 10): 300 samples; [10, 20): 950 - 300 = 650; [20, 30) is not full
    assert window_rates(marks, duration_s=25.0) == [30.0, 65.0]
    assert window_rates([], duration_s=20.0) == [0.0, 0.0]


def test_payload_is_an_agent_batch_the_app_accepts() -> None:
    pay = Payloads(scan_points=4, rng=np.random.default_rng(1))
    raw = pay.batch("run-x", 3, 5)
    head, body = raw.split(b"\r\n\r\n", 1)
    assert f"Content-Length: {len(body)}".encode() in head
    batch = parse_batch(body)
    assert isinstance(batch, TelemetryBatchIn)
    assert (batch.run_id, batch.seq) == ("run-x", 3)
    assert [s.k for s in batch.samples] == [15, 16, 17, 18, 19]
    assert [len(g) for g in batch.samples[0].groups] == [12, 12, 12]
    assert len(batch.samples[0].people or []) == 6 and len(batch.samples[0].scan or []) == 4


def test_config_refuses_a_bad_baseline() -> None:
    from studyapp.benchmarks.telemetry import TelemetryBenchConfig

    with pytest.raises(AnalysisError, match="baseline"):
        TelemetryBenchConfig(baseline_batch_samples=0)
