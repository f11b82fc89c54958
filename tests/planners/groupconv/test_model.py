"""The network: shapes, a training step, checkpoints (round trip, clear errors)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from planners.errors import ConfigError, DataFileError
from planners.groupconv.model import ConvConfig, GroupConvNet, unpatch
from planners.groupconv.predictor import (
    GroupConvPredictor,
    checkpoint_path,
    load_checkpoint,
    make_group_conv_predictor,
    save_checkpoint,
)
from planners.groupconv.raster import Grid
from planners.groupconv.train import _tensors, batch_images, loss_fn

from .walkers import walking_groups


def test_input_and_output_shapes():
    net = GroupConvNet()
    s = net.config.size_px
    assert net(torch.zeros(3, 1, 8, s, s)).shape == (3, 1, 8, s, s)
    small = GroupConvNet(ConvConfig(size_px=32, c1=4, c2=8))
    assert small(torch.zeros(2, 1, 8, 32, 32)).shape == (2, 1, 8, 32, 32)
    params = sum(p.numel() for p in net.parameters())
    assert params < 100_000  # a checkpoint far under 1 MB


@pytest.mark.parametrize("bad", [dict(history=6, horizon=8), dict(size_px=60), dict(c1=0)])
def test_bad_config_is_refused(bad):
    with pytest.raises(ConfigError):
        ConvConfig(**bad)


def test_one_training_step_lowers_the_loss_on_a_fixed_batch():
    torch.manual_seed(0)
    seqs = walking_groups(8, seed=3)
    x, y = _tensors(batch_images(seqs.hulls_m, Grid()))
    net = GroupConvNet()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    before = loss_fn(net(x), y)
    opt.zero_grad()
    before.backward()
    opt.step()
    with torch.no_grad():
        after = loss_fn(net(x), y)
    assert float(after) < float(before.detach())


def test_predictor_output_shapes():
    seqs = walking_groups(3, seed=1)
    pred = GroupConvPredictor(GroupConvNet())
    past = seqs.hulls_m[:, :8] + seqs.centre_m[:, None, None]
    polys, ok = pred.forecast(past, seqs.centre_m)
    assert polys.shape[:2] == (8, 3) and polys.shape[3] == 2
    assert ok.shape == (3, 8)
    assert pred.forecast(np.zeros((0, 8, 3, 2)), np.zeros((0, 2)))[0].shape[:2] == (8, 0)


def test_checkpoint_round_trip(tmp_path):
    torch.manual_seed(1)
    net = GroupConvNet()
    path = save_checkpoint(tmp_path / "group_conv_eth.pt", net, {"note": "test"})
    loaded, meta = load_checkpoint(path)
    assert meta == {"note": "test"}
    s = net.config.size_px
    x = torch.rand(2, 1, 8, s, s).round()
    with torch.no_grad():
        torch.testing.assert_close(loaded(x), net.eval()(x))


def test_missing_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(DataFileError, match=r"group_conv_hotel\.pt.*crowdnav train conv "
                                            r"--heldout hotel"):
        make_group_conv_predictor("hotel", directory=tmp_path)
    (tmp_path / "group_conv_eth.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(DataFileError, match="group_conv_eth.pt: not a readable"):
        load_checkpoint(tmp_path / "group_conv_eth.pt")
    torch.save({"format": "something else"}, tmp_path / "group_conv_univ.pt")
    with pytest.raises(DataFileError, match="not a group-conv checkpoint"):
        load_checkpoint(tmp_path / "group_conv_univ.pt")


def test_scenes_pick_their_held_out_checkpoint():
    assert checkpoint_path("hotel").name == "group_conv_hotel.pt"
    assert checkpoint_path("synthetic").name == "group_conv_zara1.pt"


def test_unpatch_matmul_equals_the_transposed_convolution():
    torch.manual_seed(5)
    layer = torch.nn.ConvTranspose3d(8, 3, (1, 4, 4), (1, 4, 4))
    x = torch.randn(5, 8, 6, 7, 9)
    with torch.no_grad():
        torch.testing.assert_close(unpatch(x, layer), layer(x), rtol=1e-5, atol=1e-5)
        layer.bias = None
        torch.testing.assert_close(unpatch(x, layer), layer(x), rtol=1e-5, atol=1e-5)
    with pytest.raises(ConfigError):
        unpatch(x, torch.nn.ConvTranspose3d(8, 1, 4, 2, 1))


def test_inference_forward_equals_the_module_forward():
    """Without autograd the network un-patches by matmul; with it, by its own layer (the
    committed checkpoint, on random binary images)."""
    net = make_group_conv_predictor("univ").net
    s = net.config.size_px
    x = (torch.rand(6, 1, 8, s, s) < 0.1).float()
    with torch.inference_mode():
        fast = net(x)
    with torch.no_grad():
        assert not torch.is_grad_enabled()
        fast_ng = net(x)
    slow = net(x).detach()  # grad enabled: the module's ConvTranspose3d
    torch.testing.assert_close(fast, slow, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(fast_ng, slow, rtol=1e-5, atol=1e-5)
