"""The group-conv network: a small 3D-convolutional encoder-decoder over group images.

Input: (B, 1, 8, 80, 80) binary images of one group's space at the 8 planner steps up to now
(0.1 s apart), on the grid centred on the group's centre now. Output: (B, 1, 8, 80, 80) logits
of the group's space at the 8 MPC horizon steps (0.1 .. 0.8 s ahead), same grid.

Layers (channels ``c1``, ``c2``; default 8, 16; ~21 k parameters, a ~0.1 MB checkpoint):

====================== =================================== ========================
layer                  kernel / stride                     output (C x T x H x W)
====================== =================================== ========================
patch embedding        Conv3d (1, 4, 4) / (1, 4, 4)        c1 x 8 x 20 x 20
encoder                Conv3d 3 / 2                        c2 x 4 x 10 x 10
bottleneck             Conv3d 3 / 1                        c2 x 4 x 10 x 10
decoder                ConvTranspose3d 4 / 2               c1 x 8 x 20 x 20
skip + mix             concat patch embedding, Conv3d 3    c1 x 8 x 20 x 20
un-patch               ConvTranspose3d (1, 4, 4) / (1,4,4) 1 x 8 x 80 x 80
+ stay prior           learned weight x (2 x image now - 1)  1 x 8 x 80 x 80
====================== =================================== ========================

The 4x4 patch embedding keeps the 3D convolutions on a 20 x 20 grid: one planner step runs
the model once for all groups (a few ms per group on one thread of this shared CPU), while the
decoder still draws 0.08 m pixels. Outside training (no autograd) the un-patch layer runs as
what it is, a per-voxel linear map followed by a pixel shuffle (:func:`unpatch`, one matmul):
torch's CPU ``conv_transpose3d`` spent ~27 ms on it for 17 groups, the matmul ~3 ms. The
``nn.ConvTranspose3d`` module and its weights stay (the checkpoints load unchanged; training
and the tests use the module itself). The stay prior (the image now, broadcast to every future step,
with a learned weight) lets the network spend its capacity on how the space moves and deforms.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from planners.errors import ConfigError

__all__ = ["ConvConfig", "GroupConvNet", "unpatch"]


@dataclass(frozen=True)
class ConvConfig:
    """Shape of the network and of its images (stored in every checkpoint)."""

    history: int = 8
    horizon: int = 8
    size_px: int = 80
    res_m: float = 0.08
    patch: int = 4
    c1: int = 8
    c2: int = 16

    def __post_init__(self) -> None:
        if self.history != self.horizon or self.history % 2:
            raise ConfigError("group-conv needs history == horizon, an even number of frames")
        if self.size_px % (self.patch * 2):
            raise ConfigError(f"size_px {self.size_px} must be a multiple of 2 x patch")
        if min(self.c1, self.c2, self.patch) < 1 or not self.res_m > 0:
            raise ConfigError(f"bad group-conv config {self}")

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


def unpatch(x: torch.Tensor, layer: nn.ConvTranspose3d) -> torch.Tensor:
    """``layer(x)`` for a ConvTranspose3d whose kernel equals its stride, ``(1, p, p)``.

    Such a layer maps each input voxel to its own p x p output block: ``out[b, o, t, p y + i,
    p x + j] = bias[o] + sum_c x[b, c, t, y, x] w[c, o, 0, i, j]``, so it is one matmul over
    the channels and a pixel shuffle (the same sums as torch's transposed convolution, in
    another order: equal to float32 rounding).

    Parameters
    ----------
    x : (B, C, T, Y, X) float32 features.
    layer : the transposed convolution (weight (C, O, 1, p, p), stride (1, p, p), no padding,
        bias or none).

    Returns
    -------
    (B, O, T, p Y, p X), as ``layer(x)``.
    """
    c, o, kt, p, q = layer.weight.shape
    if (kt, p, q) != tuple(layer.stride) or layer.padding != (0, 0, 0) or kt != 1 or \
            layer.output_padding != (0, 0, 0) or layer.groups != 1 or layer.dilation != (1, 1, 1):
        raise ConfigError(f"unpatch needs kernel == stride == (1, p, p), got {layer}")
    b, _, t, ny, nx = x.shape
    w = layer.weight.reshape(c, o * p * q)
    y = torch.matmul(x.permute(0, 2, 3, 4, 1), w)  # (B, T, Y, X, O p q)
    y = y.reshape(b, t, ny, nx, o, p, q).permute(0, 4, 1, 2, 5, 3, 6)  # (B, O, T, Y, p, X, q)
    y = y.reshape(b, o, t, ny * p, nx * q)
    if layer.bias is not None:
        y = y.add_(layer.bias[:, None, None, None])  # y is the matmul's own result
    return y


class GroupConvNet(nn.Module):
    """8 past group images -> logits of 8 future group images (see the module docstring)."""

    def __init__(self, config: ConvConfig | None = None) -> None:
        super().__init__()
        self.config = c = config if config is not None else ConvConfig()
        p = c.patch
        self.embed = nn.Conv3d(1, c.c1, (1, p, p), (1, p, p))
        self.down = nn.Conv3d(c.c1, c.c2, 3, 2, 1)
        self.mid = nn.Conv3d(c.c2, c.c2, 3, 1, 1)
        self.up = nn.ConvTranspose3d(c.c2, c.c1, 4, 2, 1)
        self.mix = nn.Conv3d(2 * c.c1, c.c1, 3, 1, 1)
        self.unpatch = nn.ConvTranspose3d(c.c1, 1, (1, p, p), (1, p, p))
        self.act = nn.ReLU()
        self.stay = nn.Parameter(torch.tensor(2.0))  # weight of the "stays as now" prior

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 1, history, S, S) float images in {0, 1} -> (B, 1, horizon, S, S) logits.

        Without autograd (the planner, the evaluation) the activations run in place and the
        un-patch layer as one matmul (:func:`unpatch`): the same logits, ~40 % less time.
        """
        fast = not torch.is_grad_enabled()
        act = torch.relu_ if fast else self.act
        e = act(self.embed(images * 2.0 - 1.0))
        z = act(self.mid(act(self.down(e))))
        u = act(self.up(z))
        m = act(self.mix(torch.cat([u, e], dim=1)))
        now = images[:, :, -1:] * 2.0 - 1.0  # (B, 1, 1, S, S), broadcast over the horizon
        if fast:
            return unpatch(m, self.unpatch).add_(self.stay * now)
        return self.unpatch(m) + self.stay * now
