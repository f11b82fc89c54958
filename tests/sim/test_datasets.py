"""Tests of planners.sim.datasets (Social-GAN splits, raw ETH/UCY scenes)."""

from __future__ import annotations

import numpy as np
import pytest

from planners.errors import CrowdNavError, DataFileError
from planners.paths import dataset_root
from planners.sim.datasets import finite_difference_velocity, load_sgan_split

needs_data = pytest.mark.skipif(dataset_root() is None, reason="shared ETH/UCY data absent")


def test_finite_difference_velocity_central_one_sided_and_single() -> None:
    frame = np.array([0, 1, 2, 5, 0])
    ped = np.array([1, 1, 1, 2, 3])
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 1.0], [9.0, 9.0], [1.0, 1.0]])
    vel = finite_difference_velocity(frame, ped, pos, 0.5)
    np.testing.assert_allclose(vel[0], [2.0, 0.0])  # forward (1-0)/0.5
    np.testing.assert_allclose(vel[1], [3.0, 1.0])  # central (3-0)/1.0, (1-0)/1.0
    np.testing.assert_allclose(vel[2], [4.0, 2.0])  # backward (3-1)/0.5
    np.testing.assert_allclose(vel[3], [0.0, 0.0])  # single sample
    np.testing.assert_allclose(vel[4], [0.0, 0.0])


def _write_split(root, heldout: str, split: str, name: str, text: str) -> None:
    folder = root / "sgan_splits" / heldout / split
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_text(text)


def test_sgan_split_small_file(tmp_path) -> None:
    _write_split(
        tmp_path, "zara1", "test", "toy.txt",
        "10\t1\t1.0\t2.0\n0\t1\t0.0\t2.0\n20\t1\t2.0\t2.0\n10\t2\t5.0\t5.0\n",
    )
    (traj,) = load_sgan_split("zara1", "test", root=tmp_path)
    assert traj.scene == "toy" and traj.dt_s == 0.4
    np.testing.assert_array_equal(traj.frame, [0, 1, 1, 2])
    np.testing.assert_array_equal(traj.ped_id, [1, 1, 2, 1])
    np.testing.assert_allclose(traj.vel_mps[:, 0], [2.5, 2.5, 0.0, 2.5])  # 1 m per 0.4 s


@pytest.mark.parametrize(
    ("text", "line", "msg"),
    [
        ("0\t1\t0.0\t2.0\n10\t1\t1.0\n", 2, "expected 4 numbers, got 3"),
        ("0\t1\t0.0\t2.0\n\n10\t1\tx\t1.0\n", 3, "expected 4 numbers"),
        ("0\t1\t0.0\t2.0\n15\t1\t1.0\t1.0\n", 2, "steps of 10"),
    ],
)
def test_sgan_split_malformed(tmp_path, text: str, line: int, msg: str) -> None:
    _write_split(tmp_path, "eth", "val", "bad.txt", text)
    with pytest.raises(DataFileError, match=msg) as info:
        load_sgan_split("eth", "val", root=tmp_path)
    assert info.value.line == line
    assert info.value.path.name == "bad.txt"
    assert f"bad.txt:{line}:" in str(info.value)


def test_sgan_split_unknown_names(tmp_path) -> None:
    with pytest.raises(CrowdNavError, match="known: eth, hotel"):
        load_sgan_split("nowhere", "test", root=tmp_path)
    with pytest.raises(CrowdNavError, match="train, val, test"):
        load_sgan_split("eth", "dev", root=tmp_path)
    with pytest.raises(DataFileError, match="split folder not found"):
        load_sgan_split("eth", "test", root=tmp_path)


@needs_data
@pytest.mark.dataset
def test_sgan_split_eth_test_first_rows() -> None:
    (traj,) = load_sgan_split("eth", "test")
    assert traj.scene == "biwi_eth"
    # biwi_eth.txt starts: 780 1 8.46 3.59 / 790 1 9.57 3.79 / 800 1 10.67 3.99
    ids, pos, vel = traj.at(78)
    np.testing.assert_array_equal(ids, [1])
    np.testing.assert_allclose(pos[0], [8.46, 3.59])
    np.testing.assert_allclose(vel[0], [(9.57 - 8.46) / 0.4, (3.79 - 3.59) / 0.4])
    _, _, v1 = traj.track(1)
    np.testing.assert_allclose(v1[1], [(10.67 - 8.46) / 0.8, (3.99 - 3.59) / 0.8])


@needs_data
@pytest.mark.dataset
def test_sgan_split_univ_test_has_two_files() -> None:
    names = [t.scene for t in load_sgan_split("univ", "test")]
    assert names == ["students001", "students003"]
    train = [t.scene for t in load_sgan_split("univ", "train")]
    assert "biwi_eth_train" in train and all(not n.startswith("students00") for n in train)
