"""Tests of planners.sim.trials (G-MPC CSV, the trial generator, counts)."""

from __future__ import annotations

import csv
from collections import Counter
from collections.abc import Sequence

import numpy as np
import pytest

from planners.errors import ConfigError, DataFileError
from planners.paths import benchmarks_root, dataset_root
from planners.sim import trials as tr
from planners.sim.datasets import load_scene, make_trajectories
from planners.sim.scenes import SCENE_SPECS, scene_spec
from planners.sim.synthetic import synthetic_scene
from planners.types import Trajectories

needs_csv = pytest.mark.skipif(benchmarks_root() is None, reason="shared benchmarks absent")
needs_data = pytest.mark.skipif(
    dataset_root() is None or benchmarks_root() is None, reason="shared ETH/UCY data absent"
)
HEADER = ",".join(tr.CSV_COLUMNS) + "\n"


def _csv_counts() -> tuple[dict[str, int], dict[tuple[str, str], int]]:
    """Rows per scene and per (scene, task) of the G-MPC CSV, counted with pandas.

    The route is independent of :mod:`planners.sim.trials`: a row's task is Flow when its
    unordered start/goal pair is the scene's first row's pair (the PROVENANCE.md rule, "the first
    pair of a scene is Flow"), Cross otherwise; the scene specs are not used.
    """
    import pandas as pd

    df = pd.read_csv(benchmarks_root() / tr.GMPC_FILE)
    ends = df[["start_x_m", "start_y_m", "goal_x_m", "goal_y_m"]].to_numpy()
    pairs = [frozenset({(a, b), (c, d)}) for a, b, c, d in ends]
    df["pair"] = pairs
    first = df.groupby("scene", sort=False)["pair"].first()
    df["task"] = ["flow" if p == first[sc] else "cross" for sc, p in zip(df.scene, df.pair,
                                                                           strict=True)]
    per_scene = df["scene"].value_counts().to_dict()
    per_task = df.groupby(["scene", "task"]).size().to_dict()
    return {str(k): int(v) for k, v in per_scene.items()}, {
        (str(a), str(b)): int(v) for (a, b), v in per_task.items()}


def test_travel_steps_and_time_limits_by_hand() -> None:
    # ETH flow: 23 m / 1.75 m/s = 13.14 s = 131.4 steps -> 131; x3 = 393 (the CSV), x6 = 786
    assert tr.travel_steps((-8, 5), (15, 5)) == 131
    assert tr.time_limit_steps((-8, 5), (15, 5), time_factor=3) == 393
    assert tr.time_limit_steps((-8, 5), (15, 5)) == 786
    # HOTEL flow: 15 m -> 85.7 steps rounds up to 86 -> 258 (floor would give 255)
    assert tr.time_limit_steps((2, -10.5), (2, 4.5), time_factor=3) == 258
    # ZARA1 cross 6 m -> 34.3 -> 34 -> 102
    assert tr.time_limit_steps((7.5, 8), (7.5, 2), time_factor=3) == 102
    with pytest.raises(ConfigError):
        tr.time_limit_steps((0, 0), (1, 0), time_factor=0)


def test_task_of_both_directions() -> None:
    spec = scene_spec("hotel")
    assert tr.task_of(spec, (2, -10.5), (2, 4.5)) == "flow"
    assert tr.task_of(spec, (2, 4.5), (2, -10.5)) == "flow"
    assert tr.task_of(spec, (-3, -3), (5, -3)) == "cross"
    assert tr.task_of(spec, (5, -3), (2, 4.5)) is None


@needs_csv
def test_gmpc_trials_counts_order_and_labels() -> None:
    trials = tr.load_gmpc_trials()
    per_scene, per_task = _csv_counts()
    assert len(trials) == sum(per_scene.values()) == 732  # 732: ../shared PROVENANCE.md
    assert [t.trial_id for t in trials] == list(range(732))
    assert Counter(t.scene for t in trials) == per_scene
    for t in trials:
        spec = scene_spec(t.scene)
        pair = spec.flow_pair if t.task == "flow" else spec.cross_pair
        assert {t.start_m, t.goal_m} == set(pair)
    first = trials[0]
    assert (first.scene, first.task, first.start_m, first.start_frame) == (
        "eth", "flow", (-8.0, 5.0), 526)
    assert Counter((t.scene, t.task) for t in trials) == per_task


@needs_csv
def test_time_limit_factor_3_is_the_csv_column_and_6_doubles() -> None:
    path = benchmarks_root() / tr.GMPC_FILE
    with path.open(newline="") as fh:
        column = [int(r["time_limit_steps"]) for r in csv.DictReader(fh)]
    three = tr.load_gmpc_trials(time_factor=3.0)
    six = tr.load_gmpc_trials()
    assert [t.time_limit_steps for t in three] == column
    assert [t.time_limit_steps for t in six] == [2 * c for c in column]


@needs_csv
def test_hotel_start_frames_move_to_true_time_base() -> None:
    ref = tr.load_gmpc_trials(true_time_base=False)
    true = tr.load_gmpc_trials()
    for a, b in zip(ref, true, strict=True):
        if a.scene == "hotel":
            assert b.start_frame == int(np.floor(a.start_frame * 0.6 + 0.5))
        else:
            assert b.start_frame == a.start_frame
    hotel = [t for t in true if t.scene == "hotel"]
    assert hotel[0].start_frame == 1126  # 1877 x 15 / 25 = 1126.2


@needs_csv
def test_tune_trials() -> None:
    tune = tr.load_gmpc_trials(tune=True)
    assert len(tune) == 100 and {t.source for t in tune} == {"gmpc-tune"}
    assert (tune[0].scene, tune[0].task, tune[0].time_limit_steps) == ("eth", "cross", 426)


@pytest.mark.parametrize(
    ("row", "msg"),
    [
        ("atc,-8.0,5.0,15.0,5.0,526,393", "expected a scene"),
        ("eth,-8.0,5.0,15.0,5.0,526", "expected 7 columns, got 6"),
        ("eth,-8.0,five,15.0,5.0,526,393", "expected 4 numbers then 2 integers"),
        ("eth,-8.0,5.0,15.0,6.0,526,393", "is not a eth pair"),
        ("eth,-8.0,5.0,15.0,5.0,526,394", "expected time_limit_steps 393"),
        ("eth,-8.0,5.0,15.0,5.0,-1,393", "start frame >= 0"),
    ],
)
def test_bad_csv_row_names_line(tmp_path, row: str, msg: str) -> None:
    path = tmp_path / "t.csv"
    path.write_text(HEADER + "eth,5.0,0.0,5.0,12.5,571,213\n" + row + "\n")
    with pytest.raises(DataFileError, match=msg) as info:
        tr.load_gmpc_trials(path)
    assert info.value.line == 3 and "t.csv:3:" in str(info.value)


def test_bad_csv_header_and_missing(tmp_path) -> None:
    path = tmp_path / "t.csv"
    path.write_text("scene,x,y\n")
    with pytest.raises(DataFileError, match="expected the header") as info:
        tr.load_gmpc_trials(path)
    assert info.value.line == 1
    with pytest.raises(DataFileError, match="file not found"):
        tr.load_gmpc_trials(tmp_path / "none.csv")


def _standing_crowd(extra: Sequence[tuple[float, float]] = ()) -> Trajectories:
    """5 people standing inside ETH's region over frames 0..100, plus ``extra`` people."""
    spots = [(3.0, 3.0), (4.0, 4.0), (5.0, 5.0), (6.0, 6.0), (7.0, 7.0), *extra]
    frames = np.arange(101)
    f = np.tile(frames, len(spots))
    pid = np.repeat(np.arange(len(spots)), frames.size)
    pos = np.repeat(np.array(spots, float), frames.size, axis=0)
    return make_trajectories("eth", 0.1, f, pid, pos)


def test_generate_trials_hand_case() -> None:
    # Triggers 0, 30, 60, 90. Leads to the centre (5, 5): from (-8, 5) 13 m -> 74 steps,
    # (15, 5) 10 m -> 57, (5, 0) 5 m -> 29, (5, 12.5) 7.5 m -> 43.
    spec = scene_spec("eth")
    trials = tr.generate_trials(_standing_crowd(), spec)
    got = [(t.task, t.start_m, t.start_frame) for t in trials]
    assert got == [
        ("flow", (-8.0, 5.0), 16),
        ("flow", (15.0, 5.0), 3), ("flow", (15.0, 5.0), 33),
        ("cross", (5.0, 0.0), 1), ("cross", (5.0, 0.0), 31), ("cross", (5.0, 0.0), 61),
        ("cross", (5.0, 12.5), 17), ("cross", (5.0, 12.5), 47),
    ]
    assert [t.trial_id for t in trials] == list(range(8))
    assert {t.time_limit_steps for t in trials if t.task == "cross"} == {6 * 71}
    assert all(t.source == "generated" for t in trials)
    # someone 0.5 m from (5, 0) removes the three trials that start there
    blocked = tr.generate_trials(_standing_crowd([(5.0, 0.5)]), spec)
    assert len(blocked) == 5 and all(t.start_m != (5.0, 0.0) for t in blocked)
    # only 5 people stand in the region: min_peds 6 removes every trigger
    assert tr.generate_trials(_standing_crowd(), spec, min_peds=6) == []


def test_generate_trials_on_synthetic_scene_respects_the_rule() -> None:
    spec = scene_spec("synthetic")
    traj = synthetic_scene(seed=1)
    trials = tr.generate_trials(traj, spec)
    assert len(trials) >= 40
    assert {t.task for t in trials} == {"flow", "cross"}
    _assert_rule(traj, spec, trials)
    assert tr.trials_for("synthetic", "gmpc", seed=1) == trials  # synthetic is always generated


def _assert_rule(traj, spec, trials) -> None:
    (xmin, ymin), (xmax, ymax) = spec.region_m
    for t in trials:
        _, pos, _ = traj.at(t.start_frame)
        if pos.size:
            assert np.hypot(*(pos - np.array(t.start_m)).T).min() >= 1.0
        k = t.start_frame + tr.travel_steps(t.start_m, spec.region_centre_m)
        assert k % 30 == 0
        _, pos, _ = traj.at(k)
        inside = ((pos[:, 0] >= xmin) & (pos[:, 0] <= xmax) & (pos[:, 1] >= ymin)
                  & (pos[:, 1] <= ymax))
        assert inside.sum() >= 5


@needs_data
@pytest.mark.dataset
def test_generator_reproduces_the_csv_on_the_reference_time_base() -> None:
    ref = tr.load_gmpc_trials(true_time_base=False)
    for scene, spec in SCENE_SPECS.items():
        if spec.kind == "synthetic":
            continue
        traj = load_scene(scene, video_fps=spec.reference_fps)
        gen = tr.generate_trials(traj, spec)
        want = [(t.task, t.start_m, t.goal_m, t.start_frame, t.time_limit_steps)
                for t in ref if t.scene == scene]
        got = [(t.task, t.start_m, t.goal_m, t.start_frame, t.time_limit_steps) for t in gen]
        assert got == want, scene


@needs_data
@pytest.mark.dataset
def test_generated_true_base_hotel_and_clearance() -> None:
    per_scene, _ = _csv_counts()
    hotel = tr.trials_for("hotel", "generated")
    # 52 has no outside source: it is what our generator gives on HOTEL's true 25 fps base
    # (docs/data.md's counts table); what backs it is that every trial obeys the rule
    # (_assert_rule) and that on the reference 15 fps base the generator gives exactly the
    # CSV's HOTEL rows (test_generator_reproduces_the_csv_on_the_reference_time_base)
    assert len(hotel) == 52
    _assert_rule(load_scene("hotel"), scene_spec("hotel"), hotel)
    assert len(tr.trials_for("hotel", "generated", hotel_fps=15.0)) == per_scene["hotel"]
    eth = tr.trials_for("eth")
    assert len(eth) == per_scene["eth"] and eth[0].trial_id == 0 and eth[0].source == "gmpc"
    zara1 = tr.trials_for("zara1")
    assert zara1[0].trial_id == per_scene["eth"] + per_scene["hotel"]  # the CSV's row order


@needs_data
@pytest.mark.dataset
def test_counts_command(capsys) -> None:
    assert tr.main(["--counts"]) == 0
    out = capsys.readouterr().out
    per_scene, per_task = _csv_counts()

    def cell(scene: str) -> str:
        return f"{per_scene[scene]} ({per_task[scene, 'flow']}/{per_task[scene, 'cross']})"

    # columns: the G-MPC CSV, our generator on the true time base, on the reference base (=CSV)
    assert f"| eth | {cell('eth')} | {cell('eth')} | {cell('eth')} |" in out
    assert f"| hotel | {cell('hotel')} | 52 (26/26) | {cell('hotel')} |" in out  # 52: see above
    n_flow = sum(v for (_, task), v in per_task.items() if task == "flow")
    total = f"{sum(per_scene.values())} ({n_flow}/{sum(per_scene.values()) - n_flow})"
    # the generator differs from the CSV on HOTEL only: 732 - 87 + 52 = 697
    n = sum(per_scene.values()) - per_scene["hotel"] + 52
    flow = n_flow - per_task["hotel", "flow"] + 26
    assert f"| total (5 scenes) | {total} | {n} ({flow}/{n - flow}) | {total} |" in out


def test_trials_for_rejects_unknown_source() -> None:
    with pytest.raises(ConfigError, match="gmpc, generated"):
        tr.trials_for("eth", "random")
