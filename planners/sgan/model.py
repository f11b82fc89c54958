"""The Social-GAN generator without pooling (SGAN-20V-20 of Gupta et al., CVPR 2018).

Written from the paper's description and from the parameter names and shapes of the official
checkpoints, so that their ``g_state`` loads strictly:

* encoder: ``spatial_embedding`` Linear(2 -> embedding_dim) of each relative displacement, then an
  LSTM(embedding_dim -> encoder_h_dim); its final hidden state summarises the track;
* ``mlp_decoder_context``: Linear(encoder_h -> mlp_dim), ReLU, Linear(mlp_dim -> decoder_h -
  noise_dim), ReLU (every layer of the original ``make_mlp`` ends in the activation);
* noise: ``noise_dim`` gaussian values appended to the context; "global" mixing shares one noise
  vector by every pedestrian of a scene (a *group* here), "ped" mixing draws one per pedestrian;
* decoder: the context + noise is the LSTM's initial hidden state (cell state 0); it starts
  from the embedding of the last observed displacement, and at each step ``hidden2pos`` maps the
  LSTM output to the next displacement, which is embedded as the next input.

Checked: the official zara1 and eth checkpoints reproduce the published best-of-20 ADE/FDE
(0.21/0.42 and 0.58/1.13 m) on the test splits with :mod:`planners.sgan.evaluate`.

Shapes follow the original's time-major layout: ``(T, batch, 2)``. Positions are metres; one
time step is the training data's step (0.4 s for the ETH/UCY Social-GAN splits).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, cast

import torch
from torch import nn

from planners.errors import ConfigError, CrowdNavError, DataFileError


@dataclass(frozen=True)
class GeneratorConfig:
    """Architecture options (the names and defaults of the stored Social-GAN ``args``)."""

    obs_len: int = 8
    pred_len: int = 8
    embedding_dim: int = 16
    encoder_h_dim_g: int = 32
    decoder_h_dim_g: int = 32
    mlp_dim: int = 64
    noise_dim: int = 8
    noise_type: str = "gaussian"
    noise_mix_type: str = "global"
    num_layers: int = 1
    pooling_type: str = "none"
    batch_norm: bool = False
    dropout: float = 0.0

    def __post_init__(self) -> None:
        if self.pooling_type not in ("none", None):
            raise ConfigError(
                f"pooling_type {self.pooling_type!r} is not supported (only the no-pooling "
                "SGAN-20V-20 generator, sgan-models/, is implemented)"
            )
        if self.num_layers != 1 or self.batch_norm or self.dropout:
            raise ConfigError("only num_layers=1, batch_norm=False, dropout=0 are supported")
        if self.noise_type not in ("gaussian", "uniform"):
            raise ConfigError(f"noise_type must be gaussian or uniform, not {self.noise_type!r}")
        if self.noise_mix_type not in ("global", "ped"):
            raise ConfigError(
                f"noise_mix_type must be global or ped, not {self.noise_mix_type!r}"
            )
        if not 0 <= self.noise_dim < self.decoder_h_dim_g:
            raise ConfigError("noise_dim must be in [0, decoder_h_dim_g)")
        if min(self.obs_len, self.pred_len, self.embedding_dim, self.encoder_h_dim_g,
               self.mlp_dim) < 1:
            raise ConfigError("lengths and layer sizes must be positive")

    @classmethod
    def from_args(cls, args: dict[str, Any]) -> GeneratorConfig:
        """Pick the architecture options out of a stored ``args`` dict (extra keys ignored)."""
        kw: dict[str, Any] = {}
        for f in fields(cls):
            if f.name in args and args[f.name] is not None:
                kw[f.name] = args[f.name]
        nd = kw.get("noise_dim")
        if isinstance(nd, (tuple, list)):
            if len(nd) > 1:
                raise CrowdNavError(f"noise_dim {nd!r}: only a 1-d noise vector is supported")
            kw["noise_dim"] = int(nd[0]) if nd else 0
        if kw.get("pooling_type") is None:
            kw["pooling_type"] = "none"
        return cls(**kw)

    def to_args(self) -> dict[str, Any]:
        """The stored-args form (``noise_dim`` as a 1-tuple, as the original saves it)."""
        d = asdict(self)
        d["noise_dim"] = (self.noise_dim,)
        return d


class Generator(nn.Module):
    """Social-GAN generator without pooling; parameter names match the official ``g_state``."""

    def __init__(self, config: GeneratorConfig | None = None) -> None:
        super().__init__()
        self.config = cfg = config or GeneratorConfig()
        ctx = cfg.decoder_h_dim_g - cfg.noise_dim
        self.encoder = _Encoder(cfg.embedding_dim, cfg.encoder_h_dim_g)
        self.decoder = _Decoder(cfg.embedding_dim, cfg.decoder_h_dim_g)
        self.mlp_decoder_context = nn.Sequential(
            nn.Linear(cfg.encoder_h_dim_g, cfg.mlp_dim),
            nn.ReLU(),
            nn.Linear(cfg.mlp_dim, ctx),
            nn.ReLU(),
        )

    def sample_noise(
        self, n_groups: int, group: torch.Tensor, gen: torch.Generator | None
    ) -> torch.Tensor:
        """(len(group), noise_dim) noise: one vector per group ("global") or per row ("ped")."""
        cfg = self.config
        shape = (n_groups if cfg.noise_mix_type == "global" else group.shape[0], cfg.noise_dim)
        if cfg.noise_type == "gaussian":
            z = torch.randn(shape, generator=gen)
        else:
            z = torch.rand(shape, generator=gen) * 2.0 - 1.0
        return z[group] if cfg.noise_mix_type == "global" else z

    def forward(
        self,
        obs_rel: torch.Tensor,
        *,
        samples: int = 1,
        group: torch.Tensor | None = None,
        n_groups: int = 1,
        pred_len: int | None = None,
        noise: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Predict relative displacements, ``samples`` times per track.

        Parameters
        ----------
        obs_rel : (obs_len, B, 2) observed displacements p[t] - p[t-1] (the first one is 0 in the
            original's data loader).
        samples : forecasts per track. The encoder and the context MLP do not depend on the
            noise, so they run once on the B tracks; only the decoder runs on samples x B rows.
        group : (B,) int64 group index of each track in ``[0, n_groups)``; under "global" mixing
            the tracks of one group share the noise of a sample (each sample draws anew).
            None: all tracks are one group.
        pred_len : steps to predict (default: the config's).
        noise : (samples * B, noise_dim) explicit noise (overrides sampling).
        generator : torch random generator for the noise.

        Returns
        -------
        (pred_len, samples * B, 2) predicted displacements, sample-major (rows ``j*B .. j*B+B-1``
        are sample j); positions are ``last_obs + cumsum``.
        """
        cfg = self.config
        steps = cfg.pred_len if pred_len is None else int(pred_len)
        b = obs_rel.shape[1]
        ctx = self.mlp_decoder_context(self.encoder(obs_rel))
        last = obs_rel[-1]
        if samples > 1:
            ctx = ctx.repeat(samples, 1)
            last = last.repeat(samples, 1)
        if cfg.noise_dim:
            if noise is None:
                if group is None:
                    group, n_groups = torch.zeros(b, dtype=torch.int64), 1
                noise = self.sample_noise(n_groups * samples,
                                          repeat_groups(group, n_groups, samples), generator)
            ctx = torch.cat([ctx, noise.to(ctx.dtype)], dim=1)
        return self.decoder(last, ctx, steps)


class _Encoder(nn.Module):
    def __init__(self, embedding_dim: int, h_dim: int) -> None:
        super().__init__()
        self.spatial_embedding = nn.Linear(2, embedding_dim)
        self.encoder = nn.LSTM(embedding_dim, h_dim, 1)

    def forward(self, obs_rel: torch.Tensor) -> torch.Tensor:
        """(T, B, 2) displacements -> (B, h_dim) final hidden state (zero initial state)."""
        _, (h, _) = self.encoder(self.spatial_embedding(obs_rel))
        return h[0]


class _Decoder(nn.Module):
    def __init__(self, embedding_dim: int, h_dim: int) -> None:
        super().__init__()
        self.spatial_embedding = nn.Linear(2, embedding_dim)
        self.decoder = nn.LSTM(embedding_dim, h_dim, 1)
        self.hidden2pos = nn.Linear(h_dim, 2)

    def forward(self, last_rel: torch.Tensor, h0: torch.Tensor, steps: int) -> torch.Tensor:
        """(B, 2) last displacement, (B, h_dim) initial hidden -> (steps, B, 2) displacements.

        The LSTM cell is written out (gate order i, f, g, o of ``nn.LSTM``, same parameters)
        with the input embedding folded into the input weights: one step is a few small
        matrix products instead of a full ``nn.LSTM`` call, which dominates a planner step.
        """
        lstm = self.decoder
        emb = self.spatial_embedding
        w_ih = cast(torch.Tensor, lstm.weight_ih_l0)  # nn.LSTM's parameters are not typed
        b_ih = cast(torch.Tensor, lstm.bias_ih_l0)
        b_hh = cast(torch.Tensor, lstm.bias_hh_l0)
        w_in = w_ih @ emb.weight  # (4h, 2): embedding folded into the gates
        b = w_ih @ emb.bias + b_ih + b_hh
        w_hh_t = cast(torch.Tensor, lstm.weight_hh_l0).t()
        w_pos_t = self.hidden2pos.weight.t()
        h, c = h0, torch.zeros_like(h0)
        rel = last_rel
        out = []
        for _ in range(steps):
            gates = torch.addmm(torch.addmm(b, rel, w_in.t()), h, w_hh_t)
            i, f, g, o = gates.chunk(4, dim=1)
            c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
            h = torch.sigmoid(o) * torch.tanh(c)
            rel = torch.addmm(self.hidden2pos.bias, h, w_pos_t)
            out.append(rel)
        return torch.stack(out, dim=0)

    def forward_reference(
        self, last_rel: torch.Tensor, h0: torch.Tensor, steps: int
    ) -> torch.Tensor:
        """The same decoder through ``nn.LSTM`` (for checking :meth:`forward`)."""
        state = (h0.unsqueeze(0), torch.zeros_like(h0).unsqueeze(0))
        x = self.spatial_embedding(last_rel).unsqueeze(0)
        out = []
        for _ in range(steps):
            y, state = self.decoder(x, state)
            rel = self.hidden2pos(y[0])
            out.append(rel)
            x = self.spatial_embedding(rel).unsqueeze(0)
        return torch.stack(out, dim=0)


def repeat_groups(group: torch.Tensor, n_groups: int, k: int) -> torch.Tensor:
    """Group index of each row of a ``k``-times repeated, sample-major batch.

    Row ``j * n + i`` (sample j of track i) gets group ``j * n_groups + group[i]``: under
    "global" noise mixing each (sample, window) pair draws its own noise vector.
    """
    return (torch.arange(k).unsqueeze(1) * n_groups + group).reshape(-1)


def rel_to_abs(rel: torch.Tensor, start: torch.Tensor) -> torch.Tensor:
    """(T, B, 2) displacements + (B, 2) start position -> (T, B, 2) positions."""
    return torch.cumsum(rel, dim=0) + start.unsqueeze(0)


def n_parameters(module: nn.Module) -> int:
    """Number of scalar parameters."""
    return sum(p.numel() for p in module.parameters())


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a Social-GAN style checkpoint ``{'args', 'g_state', ...}`` safely.

    ``torch.load(weights_only=True)`` reads the official legacy (non-zip) pickles; they were
    saved from a GPU, so their storages say ``cuda:0`` and need ``map_location="cpu"`` on a
    CPU-only machine (without it torch refuses with "Attempting to deserialize object on a CUDA
    device"). Nothing is ever unpickled with ``weights_only=False``.
    """
    path = Path(path)
    if not path.is_file():
        raise DataFileError(path, "checkpoint file not found")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises UnpicklingError, RuntimeError, EOFError...
        raise DataFileError(path, f"not a readable torch checkpoint ({exc})") from exc
    if not isinstance(data, dict) or "g_state" not in data or "args" not in data:
        raise DataFileError(path, "expected a dict with 'args' and 'g_state'")
    if not isinstance(data["args"], dict):
        # very old Social-GAN checkpoints could store an argparse.Namespace; weights_only
        # cannot build one, so such a file is already refused above.
        raise DataFileError(path, "'args' must be a dict")
    return data


def load_generator(path: str | Path) -> Generator:
    """Build the generator from a checkpoint's ``args`` and load ``g_state`` strictly."""
    data = read_checkpoint(path)
    try:
        cfg = GeneratorConfig.from_args(data["args"])
    except (TypeError, ValueError) as exc:
        raise DataFileError(path, f"bad 'args': {exc}") from exc
    except CrowdNavError as exc:
        raise DataFileError(path, str(exc)) from exc
    gen = Generator(cfg)
    try:
        gen.load_state_dict(data["g_state"], strict=True)
    except RuntimeError as exc:
        raise DataFileError(path, f"g_state does not match the architecture: {exc}") from exc
    gen.eval()
    return gen
