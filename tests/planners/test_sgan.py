"""Social-GAN generator, predictor, training and evaluation (planners.sgan)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch

from planners.errors import CrowdNavError, DataFileError
from planners.paths import dataset_root
from planners.predictors import TrajectoryPredictor
from planners.sgan.model import Generator, GeneratorConfig, load_generator, n_parameters
from planners.sgan.predictor import (
    SganPredictor,
    fill_leading,
    interp_tracks,
    make_sgan_predictor,
    official_checkpoint,
    project_checkpoint,
    resolve_checkpoint,
    sample_history,
)
from planners.sgan.train import TrainConfig, save_checkpoint, train_generator, variety_loss
from planners.sgan.windows import Windows, make_windows
from planners.types import SCENES, Trajectories

OFFICIAL = official_checkpoint("eth", 8)
HAS_OFFICIAL = OFFICIAL is not None and OFFICIAL.is_file()
needs_official = pytest.mark.skipif(not HAS_OFFICIAL, reason="official Social-GAN models absent")
needs_data = pytest.mark.skipif(dataset_root() is None, reason="ETH/UCY data absent")

SOURCES = ["project", pytest.param("official", marks=needs_official)]


def _linear(n_in: int, n_out: int) -> int:
    return n_in * n_out + n_out  # weight + bias


def _lstm(n_in: int, n_hidden: int) -> int:
    # four gates, each with input and recurrent weights and two biases (torch's b_ih, b_hh)
    return 4 * (n_hidden * (n_in + n_hidden) + 2 * n_hidden)


def expected_parameters(cfg: GeneratorConfig) -> int:
    """Scalar parameters of the no-pooling generator, counted from its layer sizes.

    encoder: Linear(2, emb) + LSTM(emb, enc_h); context MLP: Linear(enc_h, mlp) +
    Linear(mlp, dec_h - noise); decoder: Linear(2, emb) + LSTM(emb, dec_h) + Linear(dec_h, 2).
    """
    emb, enc, dec = cfg.embedding_dim, cfg.encoder_h_dim_g, cfg.decoder_h_dim_g
    return (
        _linear(2, emb) + _lstm(emb, enc)
        + _linear(enc, cfg.mlp_dim) + _linear(cfg.mlp_dim, dec - cfg.noise_dim)
        + _linear(2, emb) + _lstm(emb, dec) + _linear(dec, 2)
    )


def test_parameter_count_from_the_layer_sizes():
    # SGAN-20V-20 sizes (embedding 16, hidden 32/32, mlp 64, noise 8): 48 + 6400 + 2112 + 1560
    # + 48 + 6400 + 66 = 16,634 by hand
    assert expected_parameters(GeneratorConfig()) == 16_634
    assert n_parameters(Generator()) == expected_parameters(GeneratorConfig())
    wide = GeneratorConfig(embedding_dim=8, encoder_h_dim_g=24, decoder_h_dim_g=40, mlp_dim=16)
    assert n_parameters(Generator(wide)) == expected_parameters(wide)


def straight_history(n=3, H=29, dt=0.1, speed=1.2, angle=np.pi / 6):
    """(n, H, 2) straight walkers at ``speed`` along ``angle``, offset 1 m apart, now at t=0."""
    t = dt * np.arange(-(H - 1), 1)
    d = np.array([np.cos(angle), np.sin(angle)])
    base = np.array([[2.0, 3.0]]) + np.arange(n)[:, None] * np.array([[0.0, 1.0]])
    return base[:, None, :] + speed * t[None, :, None] * d, d


# ------------------------------------------------------------------ checkpoints and model
@needs_official
@pytest.mark.parametrize("scene", SCENES)
def test_official_checkpoint_loads_strictly(scene):
    g = load_generator(official_checkpoint(scene, 8))
    assert n_parameters(g) == expected_parameters(GeneratorConfig())
    assert g.config.noise_dim == 8 and g.config.noise_mix_type == "global"
    assert not g.training


@pytest.mark.parametrize("scene", SCENES)
def test_committed_checkpoint_loads(scene):
    path = project_checkpoint(scene)
    data = torch.load(path, map_location="cpu", weights_only=True)
    assert {"args", "g_state", "record"} <= set(data)
    assert data["record"]["heldout"] == scene
    assert path.stat().st_size < 100_000
    assert n_parameters(load_generator(path)) == expected_parameters(GeneratorConfig())


def test_checkpoint_round_trip_and_bad_files(tmp_path):
    torch.manual_seed(1)
    g = Generator(GeneratorConfig(noise_mix_type="ped"))
    path = save_checkpoint(tmp_path / "g.pt", g, record={"note": "x"}, extra_args={})
    g2 = load_generator(path)
    assert g2.config == g.config
    for (k, a), (k2, b) in zip(g.state_dict().items(), g2.state_dict().items(), strict=True):
        assert k == k2 and torch.equal(a, b)
    # a pickle with an arbitrary global is refused by weights_only, reported as a DataFileError
    evil = tmp_path / "evil.pt"
    with evil.open("wb") as fh:
        pickle.dump({"args": {}, "g_state": {}, "x": Windows}, fh, protocol=2)
    with pytest.raises(DataFileError, match="evil.pt"):
        load_generator(evil)
    with pytest.raises(DataFileError, match="not found"):
        load_generator(tmp_path / "missing.pt")
    # wrong shapes -> strict load fails with the path
    torch.save({"args": {"encoder_h_dim_g": 16}, "g_state": g.state_dict()}, tmp_path / "w.pt")
    with pytest.raises(DataFileError, match="does not match"):
        load_generator(tmp_path / "w.pt")


def test_config_from_stored_args():
    cfg = GeneratorConfig.from_args({"noise_dim": (8,), "pooling_type": "none", "mlp_dim": 64,
                                     "batch_size": 64})
    assert cfg.noise_dim == 8 and cfg.to_args()["noise_dim"] == (8,)
    with pytest.raises(CrowdNavError, match="pooling"):
        GeneratorConfig.from_args({"pooling_type": "pool_net"})


def test_global_noise_is_shared_within_a_group():
    torch.manual_seed(0)
    g = Generator().eval()
    obs = torch.zeros(8, 4, 2)
    obs[1:, :, 0] = 0.5  # four identical tracks
    group = torch.tensor([0, 0, 1, 1])
    with torch.no_grad():
        out = g(obs, group=group, n_groups=2, generator=torch.Generator().manual_seed(3))
        two = g(obs, samples=2, group=group, n_groups=2,
                generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(out[:, 0], out[:, 1], rtol=0, atol=1e-6)
    torch.testing.assert_close(out[:, 2], out[:, 3], rtol=0, atol=1e-6)
    assert not torch.allclose(out[:, 0], out[:, 2], atol=1e-4)
    assert two.shape == (8, 8, 2)
    torch.testing.assert_close(two[:, :4], out, rtol=0, atol=1e-6)  # sample 0 = same draws
    assert not torch.allclose(two[:, 4], two[:, 0], atol=1e-4)  # sample 1 draws anew


def test_fused_decoder_matches_nn_lstm():
    torch.manual_seed(2)
    g = Generator().eval()
    last, h0 = torch.randn(5, 2), torch.randn(5, 32)
    with torch.no_grad():
        torch.testing.assert_close(g.decoder(last, h0, 6),
                                   g.decoder.forward_reference(last, h0, 6))


# ------------------------------------------------------------------ history helpers
def test_fill_leading_hand_values():
    h = np.array([[[np.nan, np.nan], [np.nan, np.nan], [1.0, 0.0], [2.0, 1.0], [3.0, 3.0]]])
    cv = fill_leading(h, pad="cv", span=1)
    np.testing.assert_allclose(cv[0, :2], [[-1.0, -2.0], [0.0, -1.0]])
    rep = fill_leading(h, pad="repeat")
    np.testing.assert_allclose(rep[0, :2], [[1.0, 0.0], [1.0, 0.0]])
    np.testing.assert_allclose(cv[0, 2:], h[0, 2:])  # known points untouched


def test_sample_history_strides_and_pads():
    h = np.arange(10.0)[None, :, None] * np.array([1.0, 0.0])  # x = 0..9
    np.testing.assert_allclose(sample_history(h, 3, 4.0)[0, :, 0], [1.0, 5.0, 9.0])
    np.testing.assert_allclose(sample_history(h, 3, 2.5)[0, :, 0], [4.0, 6.5, 9.0])
    # asking further back than the history: constant-velocity padding continues the line
    np.testing.assert_allclose(sample_history(h, 4, 4.0)[0, :, 0], [-3.0, 1.0, 5.0, 9.0])


def test_interp_tracks():
    track = np.array([[[0.0, 0.0], [4.0, 0.0], [4.0, 8.0]]])
    out = interp_tracks(track, np.array([0.0, 0.4, 0.8]), np.array([0.1, 0.4, 0.6, 0.8]))
    np.testing.assert_allclose(out[0], [[1.0, 0.0], [4.0, 0.0], [4.0, 4.0], [4.0, 8.0]])


# ------------------------------------------------------------------ predictor
@pytest.mark.parametrize("source", SOURCES)
def test_straight_walker_predicted_straight(source):
    pred = make_sgan_predictor("zara1", source=source)
    assert pred.history_steps == 29
    h, d = straight_history()
    out = pred.predict(h, dt_s=0.1, horizon=8)
    assert out.shape == (3, 8, 2)
    rel = out - h[:, -1:, :]
    along = rel @ d
    lateral = rel @ np.array([-d[1], d[0]])
    expected = 1.2 * 0.1 * np.arange(1, 9)
    assert np.abs(lateral).max() < 0.08
    np.testing.assert_allclose(along, np.broadcast_to(expected, along.shape), rtol=0.2)
    # right speed: 0.8 s ahead ~ 0.96 m (within 15 %)
    assert np.all(np.abs(along[:, -1] - 0.96) < 0.15)


@pytest.mark.parametrize("source", SOURCES)
def test_long_horizon_covers_time(source):
    pred = make_sgan_predictor("hotel", source=source)
    h, d = straight_history(n=2, speed=1.0)
    out = pred.predict(h, dt_s=0.1, horizon=30)  # 3 s ahead: 8 native steps
    assert out.shape == (2, 30, 2)
    along = (out - h[:, -1:, :]) @ d
    assert np.all(np.diff(along, axis=1) > 0)
    assert np.all(np.abs(along[:, -1] - 3.0) < 0.6)


def test_shapes_and_nan_rows():
    pred = make_sgan_predictor("eth", source="project")
    assert pred.predict(np.zeros((0, 29, 2)), dt_s=0.1, horizon=8).shape == (0, 8, 2)
    h, _ = straight_history(n=4, H=5)  # shorter than history_steps: padded
    h[2, -1] = np.nan  # entity 2 is not known now
    out = pred.predict(h, dt_s=0.1, horizon=12)
    assert out.shape == (4, 12, 2)
    assert np.isnan(out[2]).all() and not np.isnan(np.delete(out, 2, axis=0)).any()
    with pytest.raises(ValueError, match="shape"):
        pred.predict(np.zeros((3, 8)), dt_s=0.1, horizon=8)


def test_nan_padded_history_of_a_straight_walker_matches_the_full_one():
    h, _ = straight_history(n=3)
    padded = h.copy()
    padded[0, :20] = np.nan  # only the last 0.9 s known
    padded[1, :27] = np.nan  # only two points known
    a = make_sgan_predictor("zara2", source="project", seed=5).predict(h, dt_s=0.1, horizon=8)
    b = make_sgan_predictor("zara2", source="project", seed=5).predict(padded, dt_s=0.1,
                                                                       horizon=8)
    np.testing.assert_allclose(a, b, atol=1e-5)


@pytest.mark.parametrize("source", SOURCES)
def test_paper_mode_differs_and_reads_the_history_too_slowly(source):
    h, d = straight_history(n=2, speed=1.2)
    res = make_sgan_predictor("univ", source=source, resample=True)
    paper = make_sgan_predictor("univ", source=source, resample=False)
    assert paper.history_steps == 8
    a = res.predict(h, dt_s=0.1, horizon=8)
    b = paper.predict(h[:, -8:], dt_s=0.1, horizon=8)
    assert not np.allclose(a, b, atol=0.02)
    # "too slowly": paper mode takes the last 8 points, 0.1 s apart, as the model's 0.4 s
    # samples, i.e. exactly what the resampling predictor forecasts when told that the same
    # 8 points are 0.4 s apart (stride 1, interpolation at the model's own steps)
    as_if_slow = make_sgan_predictor("univ", source=source, resample=True)
    slow = as_if_slow.predict(h[:, -8:], dt_s=0.4, horizon=8)
    np.testing.assert_allclose(b, slow, atol=1e-5)
    # so the model is shown a walker at 0.12 m / 0.4 s = 0.3 m/s, a quarter of 1.2 m/s, and
    # paper mode's 8 output steps are 8 model steps (3.2 s of the model's time) put 0.1 s apart
    shown = np.linalg.norm(np.diff(h[:, -8:], axis=1), axis=2) / 0.4
    np.testing.assert_allclose(shown, 1.2 / 4)
    # the resampled forecast moves at the walker's speed: 0.12 m per 0.1 s step
    step_res = np.linalg.norm(np.diff(a, axis=1), axis=2).mean()
    assert abs(step_res - 0.12) < 0.02


def test_determinism_with_a_seed():
    h, _ = straight_history(n=5)
    h = h + np.random.default_rng(0).normal(0, 0.05, h.shape)
    p1 = make_sgan_predictor("zara1", source="project", seed=7, n_samples=3)
    p2 = make_sgan_predictor("zara1", source="project", seed=7, n_samples=3)
    p3 = make_sgan_predictor("zara1", source="project", seed=8, n_samples=3)
    a = p1.predict(h, dt_s=0.1, horizon=8)
    np.testing.assert_array_equal(a, p2.predict(h, dt_s=0.1, horizon=8))
    assert not np.array_equal(a, p3.predict(h, dt_s=0.1, horizon=8))
    second = p1.predict(h, dt_s=0.1, horizon=8)  # the noise stream moves on ...
    assert not np.array_equal(a, second)
    p1.reset()  # ... and restarts on reset
    np.testing.assert_array_equal(a, p1.predict(h, dt_s=0.1, horizon=8))


def test_checkpoint_resolution(tmp_path):
    assert project_checkpoint("synthetic-crossing").name == "predictor_zara1.pt"
    assert resolve_checkpoint("eth", source="project") == project_checkpoint("eth")
    with pytest.raises(CrowdNavError, match="no Social-GAN checkpoint"):
        resolve_checkpoint("eth", source="official", models_root=tmp_path)
    with pytest.raises(CrowdNavError, match="pred_len 8"):
        resolve_checkpoint("eth", source="project", pred_len=12)
    # auto falls back to the project's own when the official root holds nothing
    assert resolve_checkpoint("hotel", models_root=tmp_path) == project_checkpoint("hotel")
    if HAS_OFFICIAL:
        assert resolve_checkpoint("hotel") == official_checkpoint("hotel", 8)
    a = make_sgan_predictor("eth", source="project")
    b = make_sgan_predictor("eth", source="project")
    assert a.generator is b.generator  # cached


def test_sgan_predictor_implements_the_predictor_protocol():
    pred = make_sgan_predictor("eth", source="project")
    assert isinstance(pred, TrajectoryPredictor)
    assert pred.history_steps == 29  # 8 points 0.4 s apart = 2.8 s of 0.1 s rows, + now
    assert make_sgan_predictor("eth", source="project", resample=False).history_steps == 8


# ------------------------------------------------------------------ training
def _walkers(n_peds=6, n_frames=40, seed=0) -> Trajectories:
    rng = np.random.default_rng(seed)
    frames, ids, pos = [], [], []
    for i in range(n_peds):
        v = rng.uniform(0.3, 0.6, 2) * rng.choice([-1, 1], 2)
        p0 = rng.uniform(0, 10, 2)
        f = np.arange(n_frames)
        frames.append(f)
        ids.append(np.full(n_frames, i))
        pos.append(p0 + f[:, None] * v)
    frame, ped, p = np.concatenate(frames), np.concatenate(ids), np.concatenate(pos)
    order = np.lexsort((ped, frame))
    return Trajectories("toy", 0.4, frame[order], ped[order], p[order], np.zeros_like(p))


def test_make_windows_counts():
    def tr(spans):
        fr, pid = [], []
        for i, (a, b) in enumerate(spans):
            fr.append(np.arange(a, b))
            pid.append(np.full(b - a, i))
        frame, ped = np.concatenate(fr), np.concatenate(pid)
        order = np.lexsort((ped, frame))
        pos = np.stack([frame, ped], axis=1).astype(float)[order]
        return Trajectories("t", 0.4, frame[order], ped[order], pos, np.zeros_like(pos))

    # peds 0 and 1 share frames 0..16 (17 frames -> 2 windows of 16); ped 2 alone later
    w = make_windows([tr([(0, 17), (0, 20), (30, 60)])])
    assert w.n_seqs == 2 and w.n_tracks == 4
    np.testing.assert_array_equal(w.seq_start, [0, 2, 4])
    np.testing.assert_allclose(w.traj_m[2, :, 0], np.arange(1, 17))  # 2nd window starts at 1
    traj, group = w.select(np.array([1]))
    np.testing.assert_array_equal(group, [0, 0])
    np.testing.assert_allclose(traj, w.traj_m[2:4])
    with pytest.raises(CrowdNavError, match="no windows"):
        make_windows([tr([(0, 15), (0, 15)])])


def test_variety_loss_hand_value():
    true = torch.zeros(2, 2, 2)  # T=2, n=2 tracks in one window
    pred = torch.zeros(2, 4, 2)  # k=2 samples
    pred[:, 0:2, 0] = 1.0  # sample 0: error 1 per step per track -> window sum 4
    pred[:, 2:4, 0] = 0.5  # sample 1: 0.25 per step per track -> window sum 1
    loss = variety_loss(pred, true, torch.tensor([0, 0]), 1, 2)
    assert float(loss) == pytest.approx(1.0 / (2 * 2))


def test_short_training_reduces_the_loss():
    windows = make_windows([_walkers(seed=s) for s in range(3)])
    cfg = TrainConfig(steps=40, batch_seqs=4, best_k=4, lr=5e-3, lr_final=1e-3, seed=0)
    model, losses = train_generator(windows, cfg, progress=False)
    assert len(losses) == 40
    assert np.mean(losses[-8:]) < 0.5 * np.mean(losses[:8])
    # deterministic with the seed
    short = TrainConfig(steps=3, batch_seqs=4, best_k=4, seed=0)
    first = train_generator(windows, short, progress=False)[1]
    assert first == train_generator(windows, short, progress=False)[1]
    assert first != train_generator(windows, TrainConfig(steps=3, batch_seqs=4, best_k=4,
                                                         seed=1), progress=False)[1]
    pred = SganPredictor(model, n_samples=4)
    h, d = straight_history(n=1, speed=1.25)  # 0.5 m per 0.4 s step, as in the toy data
    along = (pred.predict(h, dt_s=0.1, horizon=8) - h[:, -1:, :]) @ d
    assert along[0, -1] > 0.3


def test_cli_parses_the_predictor_subcommand():
    from crowdnav.cli import build_parser

    args = build_parser("train").parse_args(["train", "predictor", "--heldout", "eth",
                                             "--steps", "3", "--seed", "2"])
    assert (args.model, args.heldout, args.steps, args.seed) == ("predictor", "eth", 3, 2)
    with pytest.raises(SystemExit):
        build_parser("train").parse_args(["train", "predictor", "--heldout", "mars"])


# ------------------------------------------------------------------ evaluation (shared data)
@pytest.mark.dataset
@needs_data
@needs_official
def test_official_zara1_reproduces_the_published_ade_fde():
    from planners.sgan.evaluate import evaluate_windows
    from planners.sgan.windows import load_windows

    m = evaluate_windows(load_generator(official_checkpoint("zara1", 8)),
                         load_windows("zara1", "test"), n_samples=20, seed=0)
    assert m["ade_sgan"] == pytest.approx(0.21, abs=0.01)
    assert m["fde_sgan"] == pytest.approx(0.42, abs=0.02)
    assert m["ade_ped"] <= m["ade_sgan"]


def test_train_command_end_to_end_on_a_tiny_dataset(tmp_path, capsys):
    """``crowdnav train predictor`` on synthetic split files: checkpoint, record, metrics."""
    from crowdnav.cli import main

    for split, seeds in (("train", (0, 1)), ("val", (2,)), ("test", (3,))):
        folder = tmp_path / "data" / "sgan_splits" / "eth" / split
        folder.mkdir(parents=True)
        for s in seeds:
            tr = _walkers(n_peds=4, n_frames=24, seed=s)
            rows = [f"{10 * f}\t{p}.0\t{x:.4f}\t{y:.4f}"
                    for f, p, (x, y) in zip(tr.frame, tr.ped_id, tr.pos_m, strict=True)]
            (folder / f"toy{s}.txt").write_text("\n".join(rows) + "\n")
    out, record_md = tmp_path / "p.pt", tmp_path / "RECORD.md"
    rc = main(["train", "predictor", "--heldout", "eth", "--steps", "4", "--batch-seqs", "4",
               "--best-k", "2", "--dataset-root", str(tmp_path / "data"), "--out", str(out),
               "--record", str(record_md), "--no-progress"])
    assert rc == 0
    data = torch.load(out, map_location="cpu", weights_only=True)
    rec = data["record"]
    assert rec["steps"] == 4 and rec["train_files"] == 2 and rec["train_windows"] == 2 * 9
    assert rec["command"].startswith("crowdnav train predictor --heldout eth --seed 0")
    assert set(rec["metrics"]) == {"val", "test"}
    assert rec["metrics"]["test"]["n_tracks"] == 4 * 9
    assert rec["metrics"]["test"]["ade_ped"] <= rec["metrics"]["test"]["ade_sgan"]
    assert "p.pt" in record_md.read_text()
    assert "test: ADE/FDE" in capsys.readouterr().out
    rc = main(["train", "predictor", "--heldout", "eth", "--eval-only", "--checkpoint", str(out),
               "--dataset-root", str(tmp_path / "data")])
    assert rc == 0 and "| eth | p |" in capsys.readouterr().out
