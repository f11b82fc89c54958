"""Tests of planners.sim.datasets (Social-GAN splits, raw ETH/UCY scenes)."""

from __future__ import annotations

import numpy as np
import pytest

from planners.errors import ConfigError, CrowdNavError, DataFileError
from planners.paths import dataset_root
from planners.sim import datasets
from planners.sim.datasets import (
    finite_difference_velocity,
    load_scene,
    load_sgan_split,
    resolve_root,
    segment_velocity,
)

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


def test_sgan_true_dt() -> None:
    assert datasets.sgan_true_dt_s("biwi_eth_train") == pytest.approx(10 / 15)
    assert datasets.sgan_true_dt_s("biwi_hotel") == 0.4
    assert datasets.sgan_true_dt_s("crowds_zara01") == 0.4


@needs_data
@pytest.mark.dataset
def test_sgan_eth_step_is_two_thirds_of_a_second() -> None:
    """biwi_eth.txt frame 790 is obsmat frame 790 at 15 fps, interpolated between 786, 792."""
    (traj,) = load_sgan_split("eth", "test")
    raw = load_scene("eth")  # 10 Hz on the true base: video frame 790 = t 52.667 s
    _, p_sgan, _ = traj.track(1)
    f_raw, p_raw, _ = raw.track(1)
    t = 790 / 15
    x = np.interp(t, f_raw * 0.1, p_raw[:, 0])
    assert p_sgan[1, 0] == pytest.approx(x, abs=0.01)  # 9.57 in the file (2 decimals)


@needs_data
@pytest.mark.dataset
def test_sgan_split_univ_test_has_two_files() -> None:
    names = [t.scene for t in load_sgan_split("univ", "test")]
    assert names == ["students001", "students003"]
    train = [t.scene for t in load_sgan_split("univ", "train")]
    assert "biwi_eth_train" in train and all(not n.startswith("students00") for n in train)


# --------------------------------------------------------------------------- raw scenes


def _ucy_metres(x_px: float, y_px: float) -> tuple[float, float]:
    """The PROVENANCE map written out by hand: a rectangle to a rectangle is affine."""
    return (
        (x_px - 476.0) * 1.81 / 86.0 + 17.5949,
        (y_px - 117.0) * 4.63 / 194.0 + 9.665722,
    )


def test_homography_fits_the_control_points_and_provenance_value() -> None:
    mapped = datasets.apply_homography(datasets.UCY_HOMOGRAPHY, datasets.UCY_IMAGE_POINTS_PX)
    np.testing.assert_allclose(mapped, datasets.UCY_WORLD_POINTS_M, atol=1e-9)
    np.testing.assert_allclose(
        datasets.ucy_pixels_to_metres(np.array([279.0, -123.0])), [13.449, 3.938], atol=5e-4
    )
    np.testing.assert_allclose(
        datasets.ucy_pixels_to_metres(np.array([[-300.0, 250.0]])), [_ucy_metres(-300, 250)]
    )


def test_fit_homography_recovers_a_projective_map() -> None:
    h = np.array([[1.2, 0.1, 3.0], [-0.2, 0.9, -1.0], [0.001, 0.002, 1.0]])
    src = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0], [4.0, 3.0]])
    dst = datasets.apply_homography(h, src)
    np.testing.assert_allclose(datasets.fit_homography(src, dst), h, atol=1e-9)


def test_interpolate_tracks_grid_and_gap() -> None:
    t = np.array([0.05, 0.45, 1.25, 0.0])
    ped = np.array([7, 7, 7, 8])
    pos = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 8.0], [1.0, 1.0]])
    frame, pid, out = datasets.interpolate_tracks(t, ped, pos, 0.1)
    np.testing.assert_array_equal(frame, [*range(1, 13), 0])
    np.testing.assert_array_equal(pid, [7] * 12 + [8])
    np.testing.assert_allclose(out[0], [0.5, 0.0])  # t = 0.1: 0.05 s of 0.4 s
    np.testing.assert_allclose(out[4], [4.0, 0.5])  # t = 0.5: 0.05 s into the 0.8 s gap
    np.testing.assert_allclose(out[5], [4.0, 1.5])  # t = 0.6: 0.15 s into the gap
    np.testing.assert_allclose(out[11], [4.0, 7.5])  # t = 1.2: 0.75 s into the gap
    np.testing.assert_allclose(out[12], [1.0, 1.0])  # a single sample stays


def _eth_root(tmp_path, text: str):
    folder = tmp_path / "raw" / "ewap_dataset" / "seq_eth"
    folder.mkdir(parents=True)
    (folder / "obsmat.txt").write_text(text)
    return tmp_path


def test_obsmat_small_file_at_15_fps(tmp_path) -> None:
    root = _eth_root(
        tmp_path,
        "  6 1 1.0 0 2.0 2.0 0 -1.0\n 12 1 2.0 0 2.0 3.0 0 1.0\n 12 2 5.0 0 5.0 0 0 0\n",
    )
    traj = load_scene("eth", root=root)
    # frames 6 and 12 at 15 fps are 0.4 s and 0.8 s: 10 Hz frames 4..8 for ped 1
    f, p, v = traj.track(1)
    np.testing.assert_array_equal(f, [4, 5, 6, 7, 8])
    np.testing.assert_allclose(p[:, 0], [1.0, 1.25, 1.5, 1.75, 2.0])
    # the annotated velocities (vx column 6, vy column 8), interpolated like the positions
    np.testing.assert_allclose(
        v, [[2.0, -1.0], [2.25, -0.5], [2.5, 0.0], [2.75, 0.5], [3.0, 1.0]], atol=1e-12
    )
    assert traj.frame.flags.writeable is False
    # finite differences of the positions instead
    _, _, v_fd = load_scene("eth", root=root, velocity="finite-difference").track(1)
    np.testing.assert_allclose(v_fd, [[2.5, 0.0]] * 5)
    with pytest.raises(CrowdNavError, match="velocity must be one of"):
        load_scene("eth", root=root, velocity="guess")


@pytest.mark.parametrize(
    ("text", "line", "msg"),
    [
        ("6 1 1.0 0 2.0 0 0 0\n12 1 2.0 0 2.0 0 0\n", 2, "expected 8 numbers, got 7"),
        ("6 1 1.0 0 2.0 0 0 0\n\n\n12 1 2.0 0 nan? 0 0 0\n", 4, "expected 8 numbers"),
        ("6.5 1 1.0 0 2.0 0 0 0\n", 1, "integer frame number"),
    ],
)
def test_obsmat_malformed(tmp_path, text: str, line: int, msg: str) -> None:
    root = _eth_root(tmp_path, text)
    with pytest.raises(DataFileError, match=msg) as info:
        load_scene("eth", root=root)
    assert info.value.line == line and info.value.path.name == "obsmat.txt"


def test_missing_raw_file_names_it(tmp_path) -> None:
    with pytest.raises(DataFileError, match="file not found") as info:
        load_scene("zara1", root=tmp_path)
    assert info.value.path.name == "crowds_zara01.vsp"


def test_no_dataset_root_says_where_to_get_it(monkeypatch, tmp_path) -> None:
    monkeypatch.delenv("CROWDNAV_DATASET_ROOT", raising=False)
    monkeypatch.setenv("CROWDNAV_SHARED_ROOT", str(tmp_path / "absent"))
    with pytest.raises(CrowdNavError) as info:
        load_scene("eth")
    text = str(info.value)
    assert "shared/datasets/eth_ucy" in text and "PROVENANCE.md" in text
    assert "CROWDNAV_DATASET_ROOT" in text and "--dataset-root" in text


def test_unknown_scene_lists_names() -> None:
    with pytest.raises(ConfigError, match="known scenes: eth, hotel, zara1, zara2, univ"):
        load_scene("atc")


def _ucy_root(tmp_path, text: str):
    folder = tmp_path / "raw" / "ucy_dataset" / "zara" / "data_zara"
    folder.mkdir(parents=True)
    (folder / "crowds_zara02.vsp").write_text(text)
    return tmp_path


def test_vsp_small_file(tmp_path) -> None:
    root = _ucy_root(
        tmp_path,
        "2 - the number of splines\n"
        "2 - Num of control points\n"
        "10.0 20.0 0 90.0 - (2D point, m_id)\n"
        "30.0 20.0 25 90.0 - (2D point, m_id)\n"
        "1 - Num of control points\n"
        "-5.0 -5.0 50 0.0 - (2D point, m_id)\n"
        "1 - number of line obstacles\n"
        "1.0 2.0 3.0 4.0 1 - left(x,y) right(x,y), type\n",
    )
    traj = load_scene("zara2", root=root)
    f, p, _ = traj.track(1)
    np.testing.assert_array_equal(f, np.arange(11))  # 25 frames at 25 fps = 1 s
    np.testing.assert_allclose(p[5], _ucy_metres(20.0, 20.0))
    f2, p2, v2 = traj.track(2)
    np.testing.assert_array_equal(f2, [20])
    np.testing.assert_allclose(p2[0], _ucy_metres(-5.0, -5.0))
    np.testing.assert_allclose(v2[0], [0.0, 0.0])


@pytest.mark.parametrize(
    ("text", "line", "msg"),
    [
        ("2 - Num of control points\n1 2 0 9 - (2D point, m_id)\n1 2 9 - x\n", 3,
         "expected 4 numbers"),
        ("3 - Num of control points\n1 2 0 9 - (2D point, m_id)\n", 3, "file ends"),
        ("abc - Num of control points\n", 1, "control-point count"),
    ],
)
def test_vsp_malformed(tmp_path, text: str, line: int, msg: str) -> None:
    root = _ucy_root(tmp_path, text)
    with pytest.raises(DataFileError, match=msg) as info:
        load_scene("zara2", root=root)
    assert info.value.line == line and info.value.path.name == "crowds_zara02.vsp"


def test_load_scene_synthetic_uses_seed() -> None:
    a = load_scene("synthetic", seed=3)
    b = load_scene("synthetic", seed=3)
    np.testing.assert_array_equal(a.pos_m, b.pos_m)
    assert a.scene == "synthetic" and a.dt_s == 0.1


@needs_data
@pytest.mark.dataset
def test_eth_annotated_row_maps_exactly() -> None:
    traj = load_scene("eth")
    # obsmat row 1: frame 780, ped 1, x 8.4568443, y 3.5880664; row 2: frame 786, 9.1255301,
    # 3.6585832. At 15 fps: t = 52.0 s and 52.4 s -> 10 Hz frames 520 and 524.
    f, p, v = traj.track(1)
    assert f[0] == 520 and f[4] == 524
    np.testing.assert_allclose(p[0], [8.4568443, 3.5880664])
    np.testing.assert_allclose(p[4], [9.1255301, 3.6585832])
    np.testing.assert_allclose(p[2], [(8.4568443 + 9.1255301) / 2, (3.5880664 + 3.6585832) / 2])
    # the annotated velocity at the annotated frame (1.6717144, 0.1762918) ...
    np.testing.assert_allclose(v[0], [1.6717144, 0.17629183], atol=1e-6)
    # ... is the forward difference: inside the first 0.4 s the finite difference equals it
    _, _, v_fd = load_scene("eth", velocity="finite-difference").track(1)
    np.testing.assert_allclose(v_fd[1], [1.6717144, 0.17629183], atol=1e-6)


@needs_data
@pytest.mark.dataset
def test_hotel_on_true_25_fps_base() -> None:
    # ped 1: frame 1 (1.3983781, -5.7433032), frame 11 (1.2675450, -6.4154175)
    f, p, v = load_scene("hotel").track(1)
    np.testing.assert_array_equal(f, [1, 2, 3, 4])  # t = 0.04 .. 0.44 s
    np.testing.assert_allclose(p[0], [1.3983781 + 0.15 * (1.2675450 - 1.3983781),
                                      -5.7433032 + 0.15 * (-6.4154175 + 5.7433032)])
    # the annotated velocity (-0.32708274, -1.6802858) is the 0.4 s difference: true base
    _, _, v_fd = load_scene("hotel", velocity="finite-difference").track(1)
    np.testing.assert_allclose(v_fd, [[-0.32708274, -1.6802858]] * 4, atol=1e-6)
    # by default the annotated velocities of frames 1 and 11, interpolated at t = 0.1 .. 0.4 s
    raw = np.loadtxt(resolve_root(None) / "raw/ewap_dataset/seq_hotel/obsmat.txt")
    rows = raw[raw[:, 1] == 1][:2]
    assert rows[:, 0].tolist() == [1.0, 11.0]
    w = (np.array([0.1, 0.2, 0.3, 0.4]) - 0.04)[:, None] / 0.4
    np.testing.assert_allclose(v, (1 - w) * rows[0, [5, 7]] + w * rows[1, [5, 7]], atol=1e-9)
    # with the reference's 15 fps the annotated values would not match: finite differences
    f15, _, v15 = load_scene("hotel", video_fps=15.0).track(1)
    np.testing.assert_array_equal(f15, np.arange(1, 8))  # t = 1/15 .. 11/15 s
    np.testing.assert_allclose(v15[0], [-0.32708274 * 0.6, -1.6802858 * 0.6], atol=1e-6)


@needs_data
@pytest.mark.dataset
def test_zara1_first_control_point() -> None:
    f, p, _ = load_scene("zara1").track(1)
    # spline 1: (279, -123) at frame 0, (218, -123) at frame 25 (1 s -> 10 Hz frame 10)
    assert f[0] == 0
    np.testing.assert_allclose(p[0], [13.449, 3.938], atol=5e-4)  # PROVENANCE value
    np.testing.assert_allclose(p[0], _ucy_metres(279, -123))
    np.testing.assert_allclose(p[5], _ucy_metres((279 + 218) / 2, -123))


@needs_data
@pytest.mark.dataset
def test_zara2_and_univ_interpolated_rows() -> None:
    # zara02 spline 1: (358, -66) @ 6, (268, -62) @ 49 -> t 0.24 s .. 1.96 s
    f, p, _ = load_scene("zara2").track(1)
    assert f[0] == 3
    w = (0.3 - 0.24) / (1.96 - 0.24)
    np.testing.assert_allclose(p[0], _ucy_metres(358 - 90 * w, -66 + 4 * w))
    # students003 spline 1: (70, -35) @ 0, (136, -23) @ 37 -> t 0 .. 1.48 s
    f, p, _ = load_scene("univ").track(1)
    assert f[0] == 0
    np.testing.assert_allclose(p[10], _ucy_metres(70 + 66 / 1.48, -35 + 12 / 1.48))


@needs_data
@pytest.mark.dataset
def test_all_scenes_sorted_and_sized() -> None:
    for name, n_peds in [("eth", 360), ("hotel", 389), ("zara1", 148), ("zara2", 204),
                         ("univ", 434)]:
        traj = load_scene(name)
        assert len(np.unique(traj.ped_id)) == n_peds
        key = traj.frame * 10**6 + traj.ped_id
        assert np.all(np.diff(key) > 0)
        assert load_scene(name) is traj  # cached


def test_segment_velocity_by_hand() -> None:
    # track 1: t 0, 1, 3 s; track 2: one point; given out of order
    t = np.array([3.0, 0.0, 5.0, 1.0])
    ped = np.array([1, 1, 2, 1])
    pos = np.array([[1.0, 2.0], [0.0, 0.0], [7.0, 7.0], [1.0, 0.0]])
    vel = segment_velocity(t, ped, pos)
    # each point: the segment that starts there; the last: the one that ends there
    np.testing.assert_allclose(vel, [[0.0, 1.0], [1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])


def test_vsp_velocity_is_the_segments_interpolated(tmp_path) -> None:
    """UCY velocities as the paper's loader: per control point the velocity of the segment
    that starts there, interpolated like the positions; ``annotated-ucy-fd`` keeps ours."""
    root = _ucy_root(
        tmp_path,
        "3 - Num of control points\n"
        "10.0 20.0 0 90.0 - (2D point, m_id)\n"
        "30.0 20.0 25 90.0 - (2D point, m_id)\n"
        "30.0 60.0 75 90.0 - (2D point, m_id)\n",
    )
    m = lambda x, y: np.asarray(_ucy_metres(x, y))  # noqa: E731
    v0 = m(30.0, 20.0) - m(10.0, 20.0)  # over 1 s
    v1 = (m(30.0, 60.0) - m(30.0, 20.0)) / 2.0  # over 2 s
    f, _, v = load_scene("zara2", root=root).track(1)
    np.testing.assert_array_equal(f, np.arange(31))
    np.testing.assert_allclose(v[0], v0, rtol=1e-9, atol=1e-12)
    # half way to the next point
    np.testing.assert_allclose(v[5], (v0 + v1) / 2, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(v[10], v1, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(v[30], v1, rtol=1e-9, atol=1e-12)
    _, _, v_fd = load_scene("zara2", root=root, velocity="annotated-ucy-fd").track(1)
    # central difference on segment 0
    np.testing.assert_allclose(v_fd[5], v0, rtol=1e-9, atol=1e-12)
