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
decoder still draws 0.08 m pixels. The stay prior (the image now, broadcast to every future step,
with a learned weight) lets the network spend its capacity on how the space moves and deforms.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from planners.errors import ConfigError

__all__ = ["ConvConfig", "GroupConvNet"]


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
        """(B, 1, history, S, S) float images in {0, 1} -> (B, 1, horizon, S, S) logits."""
        e = self.act(self.embed(images * 2.0 - 1.0))
        z = self.act(self.mid(self.act(self.down(e))))
        u = self.act(self.up(z))
        m = self.act(self.mix(torch.cat([u, e], dim=1)))
        now = images[:, :, -1:] * 2.0 - 1.0  # (B, 1, 1, S, S), broadcast over the horizon
        return self.unpatch(m) + self.stay * now
