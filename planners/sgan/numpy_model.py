"""The Social-GAN generator evaluated with numpy: the same numbers as the torch module, faster
on a planner step's few tracks.

A planner step forecasts about ten tracks with 20 samples each over two 0.4 s steps. Through
torch that is some 60 small operator calls whose dispatch costs more than their arithmetic;
:class:`NumpyGenerator` evaluates the same network (float32, the checkpoint's weights) with a
third of the calls:

* each spatial embedding is folded into its LSTM's input weights (``W_ih (W_emb x + b_emb) =
  (W_ih W_emb) x + W_ih b_emb``), so an input step is one (B, 2) x (2, 4h) product, and the
  encoder's inputs are projected for all observed steps at once;
* the gates are reordered to (i, f, o, g) and the sigmoid gates' weights halved, so one
  ``tanh`` call covers all four (``sigmoid(x) = (1 + tanh(x / 2)) / 2``);
* the first decoder step runs on the B tracks, not on samples x B rows: its hidden state is
  ``[context; noise]`` and its cell state 0, so its gates are the tracks' part plus the noise
  part, added by broadcasting.

The noise is drawn by the torch module's own :meth:`~planners.sgan.model.Generator.sample_noise`
with the caller's ``torch.Generator``, so a seeded stream gives the same samples on both paths;
the outputs agree to float32 rounding (tested against :class:`~planners.sgan.model.Generator`).
"""

from __future__ import annotations

from typing import cast

import numpy as np
import torch

from planners.sgan.model import Generator, repeat_groups

__all__ = ["NumpyGenerator"]


def _f64(param: object) -> np.ndarray:
    """A module parameter as a float64 array (torch's module attributes are not typed)."""
    return cast(torch.Tensor, param).detach().to(torch.float64).numpy()


def _f32(param: object) -> np.ndarray:
    """A module parameter as a contiguous float32 array."""
    return np.ascontiguousarray(_f64(param), dtype=np.float32)


def _gates_ifog(w: np.ndarray, h: int) -> np.ndarray:
    """Rows (or entries) of torch's gate order (i, f, g, o) reordered to (i, f, o, g)."""
    return np.concatenate([w[: 2 * h], w[3 * h : 4 * h], w[2 * h : 3 * h]], axis=0)


class _Lstm:
    """One LSTM layer with its input embedding folded in; weights transposed, (i, f, o, g).

    The (i, f, o) rows are halved (exact: a power of two), so that one ``tanh`` over all the
    gates gives ``sigmoid(x) = (1 + tanh(x / 2)) / 2`` for them and ``tanh`` for ``g``.
    """

    def __init__(self, lstm: torch.nn.LSTM, embedding: torch.nn.Linear) -> None:
        h = lstm.hidden_size
        w_ih, w_hh = _f64(lstm.weight_ih_l0), _f64(lstm.weight_hh_l0)
        b = w_ih @ _f64(embedding.bias) + _f64(lstm.bias_ih_l0) + _f64(lstm.bias_hh_l0)
        half = np.r_[np.full(3 * h, 0.5), np.ones(h)]
        self.h = h
        self.w_in = (_gates_ifog(w_ih @ _f64(embedding.weight), h) * half[:, None]).T.astype(
            np.float32)  # (2, 4h)
        self.b = (_gates_ifog(b, h) * half).astype(np.float32)  # (4h,)
        self.w_hh = (_gates_ifog(w_hh, h) * half[:, None]).T.astype(np.float32).copy()  # (h, 4h)

    def cell(self, gates: np.ndarray, c: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """(B, 4h) gate pre-activations (i, f, o halved) and (B, h) cell state (None: 0) ->
        the new (h, c)."""
        h = self.h
        t = np.tanh(gates)
        ifo = t[:, : 3 * h] * np.float32(0.5) + np.float32(0.5)
        g = t[:, 3 * h :]
        c_new = ifo[:, :h] * g if c is None else ifo[:, h : 2 * h] * c + ifo[:, :h] * g
        return ifo[:, 2 * h :] * np.tanh(c_new), c_new


class NumpyGenerator:
    """A loaded :class:`~planners.sgan.model.Generator`'s forward pass in numpy (float32).

    The weights are copied at construction (later changes to the module are not seen).
    """

    def __init__(self, generator: Generator) -> None:
        self.module = generator
        self.config = cfg = generator.config
        enc, dec = generator.encoder, generator.decoder
        self.encoder = _Lstm(enc.encoder, enc.spatial_embedding)
        self.decoder = _Lstm(dec.decoder, dec.spatial_embedding)
        mlp = generator.mlp_decoder_context
        self.w1, self.b1 = _f32(mlp[0].weight).T.copy(), _f32(mlp[0].bias)
        self.w2, self.b2 = _f32(mlp[2].weight).T.copy(), _f32(mlp[2].bias)
        self.w_pos = _f32(dec.hidden2pos.weight).T.copy()  # (h, 2)
        self.b_pos = _f32(dec.hidden2pos.bias)
        n_ctx = cfg.decoder_h_dim_g - cfg.noise_dim
        self.w_hh_ctx = self.decoder.w_hh[:n_ctx]  # (ctx, 4h) rows of the context part
        self.w_hh_noise = self.decoder.w_hh[n_ctx:]  # (noise, 4h)
        self._rows: dict[tuple[int, int], torch.Tensor] = {}  # noise row index per (b, samples)

    def noise(self, b: int, samples: int, generator: torch.Generator | None) -> np.ndarray:
        """(samples * b, noise_dim) noise, drawn as :meth:`Generator.forward` draws it for
        ``b`` tracks in one group (the same calls on ``generator``, so the same values: under
        "global" mixing the draw is one vector per sample whatever ``b``)."""
        rows = self._rows.get((b, samples))
        if rows is None:
            rows = repeat_groups(torch.zeros(b, dtype=torch.int64), 1, samples)
            if len(self._rows) < 64:
                self._rows[(b, samples)] = rows
        z = self.module.sample_noise(samples, rows, generator)
        return z.numpy().astype(np.float32, copy=False)

    def __call__(
        self,
        obs_rel: np.ndarray,
        *,
        samples: int = 1,
        pred_len: int | None = None,
        generator: torch.Generator | None = None,
        noise: np.ndarray | None = None,
    ) -> np.ndarray:
        """Predicted displacements, as :meth:`Generator.forward` with every track in one group.

        Parameters
        ----------
        obs_rel : (obs_len, B, 2) observed displacements (the first one 0), metres per step.
        samples : forecasts per track.
        pred_len : steps to predict (default: the config's).
        generator : torch random generator for the noise.
        noise : (samples * B, noise_dim) explicit noise instead (sample-major rows).

        Returns
        -------
        (pred_len, samples * B, 2) float32 displacements, sample-major.
        """
        cfg = self.config
        steps = cfg.pred_len if pred_len is None else int(pred_len)
        rel = np.asarray(obs_rel, dtype=np.float32)
        T, b = rel.shape[0], rel.shape[1]
        enc, dec = self.encoder, self.decoder
        xin = rel @ enc.w_in + enc.b  # (T, B, 4h): every input step at once
        h, c = enc.cell(xin[0], None)
        for t in range(1, T):
            h, c = enc.cell(xin[t] + h @ enc.w_hh, c)
        ctx = np.maximum(np.maximum(h @ self.w1 + self.b1, 0.0) @ self.w2 + self.b2, 0.0)
        out = np.empty((steps, samples * b, 2), dtype=np.float32)
        if steps == 0:
            return out
        # first decoder step: hidden [ctx; noise], cell 0 -> track part + noise part
        gates = rel[-1] @ dec.w_in + dec.b + ctx @ self.w_hh_ctx  # (B, 4h)
        gates = np.broadcast_to(gates, (samples, b, gates.shape[1]))
        if cfg.noise_dim and noise is None and cfg.noise_mix_type == "global":
            # one vector per sample, shared by the tracks: its part broadcasts over them
            z = self.noise(1, samples, generator)  # (samples, noise_dim), the same draws
            gates = gates + (z @ self.w_hh_noise)[:, None, :]
        elif cfg.noise_dim:
            z = self.noise(b, samples, generator) if noise is None else np.asarray(
                noise, dtype=np.float32)
            gates = gates + (z @ self.w_hh_noise).reshape(samples, b, -1)
        h, c = dec.cell(gates.reshape(samples * b, -1), None)
        r = h @ self.w_pos + self.b_pos
        out[0] = r
        for k in range(1, steps):
            h, c = dec.cell(r @ dec.w_in + dec.b + h @ dec.w_hh, c)
            r = h @ self.w_pos + self.b_pos
            out[k] = r
        return out
