"""What the agent reports for the run metrics and which drive model its planners are told:
ground-truth people in every sim sample beside the tracked ones; crowdattn-rl planning as a
differential drive within the robot's limits (no HTTP: the agent's core steps as fast as it
can, ``realtime=False``)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from analysis.path_metrics import path_metrics
from planners.agent.app import RunRequest, start_run_from_request
from planners.agent.backends.sim import SimBackend
from planners.agent.planning import resolve_planner
from planners.agent.runner import Agent
from planners.agent.spool import TelemetrySpool
from planners.rl.planner import CrowdAttnPlanner

V_MAX, OMEGA_MAX = 0.8, math.radians(45.0)


def run_offline(agent_settings, **request) -> tuple[dict, list[dict], list[dict]]:
    """One run of the core agent, spooled but never sent: (status, samples, events); no
    heartbeat watchdog and no step deadline (a loaded shared CPU is not under test)."""
    settings = agent_settings(realtime=False, heartbeat_timeout_s=3600.0,
                              step_deadline_ms=10_000.0)
    spool = TelemetrySpool(settings.spool_path)
    agent = Agent(settings, SimBackend(), spool)
    run_id = start_run_from_request(
        agent, RunRequest(telemetry_url="http://127.0.0.1:9/unused", **request))
    assert agent.wait(timeout_s=300)
    batches = [json.loads(b.body) for b in spool.batches(run_id)]
    spool.close()
    samples = [s for b in batches for s in b["samples"]]
    events = [e for b in batches for e in b["events"]]
    return agent.run_status(run_id), samples, events


def _metrics(samples: list[dict]) -> dict[str, float | None]:
    return path_metrics(
        t_s=np.array([s["t_s"] for s in samples]),
        xy_m=np.array([s["pose"][:2] for s in samples]),
        people=[s["people"] for s in samples],
        people_truth=[s["people_truth"] for s in samples],
        step_ms=np.array([np.nan if s["step_ms"] is None else s["step_ms"] for s in samples]))


def test_sim_samples_carry_the_true_people_beside_the_tracked(agent_settings) -> None:
    status, samples, events = run_offline(
        agent_settings, planner="edge-mpc", scenario="cross", start_positions=[0, 1, 2],
        seed=1, time_limit_s=60.0)
    assert status["state"] == "goal", (status, events)
    # every sample: the simulator's people, at the start all 6 (3 groups of 2, ids 1..6),
    # [id, x, y, vx, vy]; a person who reached their walking goal leaves the crowd
    assert all(s["people_truth"] is not None for s in samples)
    assert {p[0] for p in samples[0]["people_truth"]} == set(range(1, 7))
    assert all(len(p) == 5 for s in samples for p in s["people_truth"])
    # the tracked people are scan-cluster centroids, not the true people: two people side by
    # side are one cluster at times (how often depends on the path: occlusion), and a
    # centroid lies on a person's near side, not at the centre
    counts = [(len(s["people"]), len(s["people_truth"])) for s in samples]
    assert any(0 < c < t for c, t in counts), counts
    s5 = samples[5]
    t0 = np.array([p[1:3] for p in s5["people_truth"]])
    c0 = np.array([p[1:3] for p in s5["people"]])
    offset = np.linalg.norm(c0[:, None] - t0[None], axis=2).min(axis=1)
    assert offset.max() > 0.05, offset
    m = _metrics(samples)
    true_d, tracked_d = m["min_dist_true_people_m"], m["min_dist_tracked_people_m"]
    assert true_d is not None and tracked_d is not None
    # no collision was counted, and the agent counts one below 0.5 m to a true person
    assert true_d >= 0.5
    # by hand at the step of the closest approach
    d = [math.hypot(p[1] - s["pose"][0], p[2] - s["pose"][1])
         for s in samples for p in s["people_truth"]]
    assert true_d == pytest.approx(min(d))
    print(f"edge-mpc cross seed 1: min dist true {true_d:.3f} m, tracked {tracked_d:.3f} m")


def test_ground_truth_people_planner_gets_the_truth_as_its_tracked_people(agent_settings
                                                                         ) -> None:
    _, samples, _ = run_offline(
        agent_settings, planner="ped-linear", scenario="flow", start_positions=[0, 1, 2],
        seed=2, time_limit_s=3.0, perception="tracked", params={"ground_truth_people": True})
    assert all(s["people"] == s["people_truth"] for s in samples)


def test_crowdattn_rl_is_told_the_differential_drive(agent_settings) -> None:
    settings = agent_settings()
    assert "crowdattn-rl" in settings.unicycle_planners
    onboard, planner = resolve_planner("crowdattn-rl", perception=None, params={},
                                       settings=settings, robot="sim")
    assert isinstance(planner, CrowdAttnPlanner)
    assert (planner.kinematics, planner.v_max_mps) == ("unicycle", 0.8)
    assert planner.omega_max_radps == pytest.approx(OMEGA_MAX)
    assert onboard.drive == "unicycle" and onboard.status_fields()["planner_drive"] == "unicycle"
    # a planner not in unicycle_planners is told holonomic, and its status says so
    other, built = resolve_planner("ped-linear", perception=None, params={}, settings=settings,
                                   robot="sim")
    assert other.drive == "holonomic" and other.status_fields() == {"planner_drive": "holonomic"}
    # with crowdattn-rl taken out of unicycle_planners it is told holonomic (the old setting)
    holo, rl = resolve_planner("crowdattn-rl", perception=None, params={},
                               settings=agent_settings(unicycle_planners=("edge-mpc",)),
                               robot="sim")
    assert holo.drive == "holonomic" and rl.kinematics == "holonomic"  # type: ignore[attr-defined]
    del built, rl


def test_the_robot_runs_the_field_drive_policy_unless_told_otherwise(agent_settings) -> None:
    from planners.rl.checkpoint import DEFAULT_CHECKPOINT, FIELD_CHECKPOINT, load_policy

    _, planner = resolve_planner("crowdattn-rl", perception=None, params={},
                                 settings=agent_settings(), robot="sim")
    assert planner.checkpoint == FIELD_CHECKPOINT != DEFAULT_CHECKPOINT  # type: ignore[attr-defined]
    env = load_policy(FIELD_CHECKPOINT)[1]  # trained for the field robot, on a camera tracker
    assert env.tracker is not None and env.scenario.p_unicycle == 1.0
    assert env.scenario.v_max_mps == (0.8, 0.8)
    # the setting, and a run's params over it
    _, other = resolve_planner("crowdattn-rl", perception=None, params={},
                               settings=agent_settings(rl_checkpoint=DEFAULT_CHECKPOINT),
                               robot="sim")
    assert other.checkpoint == DEFAULT_CHECKPOINT  # type: ignore[attr-defined]
    _, asked = resolve_planner("crowdattn-rl", perception=None,
                               params={"checkpoint": str(DEFAULT_CHECKPOINT)},
                               settings=agent_settings(), robot="sim")
    assert asked.checkpoint == DEFAULT_CHECKPOINT  # type: ignore[attr-defined]
    # told holonomic (crowdattn-rl out of unicycle_planners): the benchmark's policy
    _, holo = resolve_planner("crowdattn-rl", perception=None, params={},
                              settings=agent_settings(unicycle_planners=("edge-mpc",)),
                              robot="sim")
    assert holo.checkpoint == DEFAULT_CHECKPOINT  # type: ignore[attr-defined]
    # the benchmark's registry default stays the Table I policy
    from planners.registry import make_planner

    assert make_planner("crowdattn-rl").checkpoint == DEFAULT_CHECKPOINT  # type: ignore[attr-defined]


@pytest.mark.parametrize("scenario", ["cross", "flow"])
def test_crowdattn_rl_commands_within_the_robots_limits(agent_settings, scenario: str) -> None:
    status, samples, events = run_offline(
        agent_settings, planner="crowdattn-rl", scenario=scenario, start_positions=[0, 1, 2],
        seed=3, time_limit_s=40.0)
    assert status["planner_drive"] == "unicycle"
    assert "planner_stand_in" not in status
    assert status["state"] in ("goal", "collision", "timeout", "stuck", "left_field"), events
    # the policy's own unicycle commands, not converted holonomic ones
    assert {s["cmd_kind"] for s in samples} == {"unicycle"}
    cmds = np.array([s["cmd"] for s in samples])
    assert cmds[:, 0].min() >= 0.0  # never backwards
    assert cmds[:, 0].max() <= V_MAX + 1e-4  # samples are rounded to 0.1 mm(/s)
    assert np.abs(cmds[:, 1]).max() <= OMEGA_MAX + 1e-4
    # it drove, and turned: the limits were reached, not just never approached
    assert cmds[:, 0].max() > 0.7 and np.abs(cmds[:, 1]).max() > 0.3
    # the robot moved as told: speed between samples within 0.8 m/s
    xy = np.array([s["pose"][:2] for s in samples])
    t = np.array([s["t_s"] for s in samples])
    # (poses are rounded to 0.1 mm: up to 1.5 mm/s of rounding between two of them)
    assert (np.hypot(*np.diff(xy, axis=0).T) / np.diff(t)).max() <= V_MAX + 2e-3
