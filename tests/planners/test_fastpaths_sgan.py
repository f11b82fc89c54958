"""The numpy evaluation of the Social-GAN generator against the torch module, and the thread
caps of a planner step (:mod:`planners.threads`)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from planners.errors import ConfigError
from planners.sgan.model import Generator, GeneratorConfig
from planners.sgan.numpy_model import NumpyGenerator
from planners.sgan.predictor import SganPredictor, make_sgan_predictor
from planners.threads import ThreadLimit

CONFIGS = [
    GeneratorConfig(),
    GeneratorConfig(noise_mix_type="ped"),
    GeneratorConfig(noise_type="uniform"),
    GeneratorConfig(noise_dim=0),
    GeneratorConfig(embedding_dim=8, encoder_h_dim_g=16, decoder_h_dim_g=24, mlp_dim=20,
                    noise_dim=4),
]


def _random_generator(cfg: GeneratorConfig, seed: int) -> Generator:
    torch.manual_seed(seed)
    gen = Generator(cfg)
    with torch.no_grad():  # larger than the default init, so every gate saturates somewhere
        for p in gen.parameters():
            p.mul_(3.0)
    return gen.eval()


def _displacements(rng: np.random.Generator, T: int, b: int) -> np.ndarray:
    rel = rng.normal(0.0, 0.4, (T, b, 2)).astype(np.float32)
    rel[0] = 0.0
    return rel


@pytest.mark.parametrize("cfg", CONFIGS, ids=["default", "ped-noise", "uniform", "no-noise",
                                              "other-sizes"])
def test_numpy_generator_matches_the_module(cfg: GeneratorConfig) -> None:
    gen = _random_generator(cfg, 3)
    fast = NumpyGenerator(gen)
    rng = np.random.default_rng(5)
    for b, samples, steps in [(1, 1, 1), (7, 20, 2), (12, 3, 8), (30, 20, 3)]:
        rel = _displacements(rng, 8, b)
        with torch.inference_mode():
            ref = gen(torch.from_numpy(rel), samples=samples, pred_len=steps,
                      generator=torch.Generator().manual_seed(11)).numpy()
        ours = fast(rel, samples=samples, pred_len=steps,
                    generator=torch.Generator().manual_seed(11))
        assert ours.shape == ref.shape == (steps, samples * b, 2)
        np.testing.assert_allclose(ours, ref, rtol=0, atol=2e-5)
        assert np.abs(ref).max() > 0.1  # not a trivially small output


def test_numpy_generator_takes_explicit_noise_and_other_lengths() -> None:
    gen = _random_generator(GeneratorConfig(), 4)
    fast = NumpyGenerator(gen)
    rng = np.random.default_rng(6)
    rel = _displacements(rng, 5, 4)  # a shorter observation than the config's 8
    noise = rng.normal(size=(3 * 4, 8)).astype(np.float32)
    with torch.inference_mode():
        ref = gen(torch.from_numpy(rel), samples=3, noise=torch.from_numpy(noise)).numpy()
    np.testing.assert_allclose(fast(rel, samples=3, noise=noise), ref, rtol=0, atol=2e-5)
    assert ref.shape[0] == 8  # pred_len defaults to the config's


def test_numpy_generator_on_the_checkpoints() -> None:
    pred = make_sgan_predictor("zara1", source="project", backend="torch")
    gen = pred.generator
    fast = NumpyGenerator(gen)
    rel = _displacements(np.random.default_rng(7), 8, 9)
    with torch.inference_mode():
        ref = gen(torch.from_numpy(rel), samples=20, pred_len=2,
                  generator=torch.Generator().manual_seed(0)).numpy()
    got = fast(rel, samples=20, pred_len=2, generator=torch.Generator().manual_seed(0))
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-5)


def _histories(rng: np.random.Generator, n: int, H: int = 29) -> np.ndarray:
    v = rng.normal(0.0, 1.0, (n, 1, 2))
    t = 0.1 * np.arange(-(H - 1), 1)[None, :, None]
    hist = rng.uniform(0, 10, (n, 1, 2)) + v * t + rng.normal(0, 0.02, (n, H, 2))
    hist[rng.random(n) < 0.4, : int(rng.integers(1, H))] = np.nan  # young tracks
    return hist


@pytest.mark.parametrize("resample", [True, False])
def test_predictor_backends_agree_over_a_noise_stream(resample: bool) -> None:
    fast = make_sgan_predictor("eth", source="project", resample=resample)
    ref = make_sgan_predictor("eth", source="project", resample=resample, backend="torch")
    assert fast.backend == "numpy" and ref.backend == "torch"
    rng = np.random.default_rng(8)
    for _ in range(10):  # consecutive calls draw the same noise on both
        hist = _histories(rng, int(rng.integers(1, 25)), fast.history_steps)
        a = fast.predict(hist, dt_s=0.1, horizon=8)
        b = ref.predict(hist, dt_s=0.1, horizon=8)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-5)
    fast.reset()
    ref.reset()
    hist = _histories(rng, 6, fast.history_steps)
    np.testing.assert_allclose(fast.predict(hist, dt_s=0.1, horizon=8),
                               ref.predict(hist, dt_s=0.1, horizon=8), rtol=0, atol=1e-5)


def test_predictor_rejects_an_unknown_backend() -> None:
    gen = _random_generator(GeneratorConfig(), 0)
    with pytest.raises(ConfigError, match="backend must be 'numpy' or 'torch', not 'jax'"):
        SganPredictor(gen, backend="jax")  # type: ignore[arg-type]


def test_thread_limit_caps_and_restores_torch_and_blas() -> None:
    from threadpoolctl import threadpool_info

    def blas_threads() -> list[int]:
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    before_torch, before_blas = torch.get_num_threads(), blas_threads()
    torch.set_num_threads(2)
    try:
        limit = ThreadLimit(1)
        with limit:
            assert torch.get_num_threads() == 1
            assert all(n == 1 for n in blas_threads())
        assert torch.get_num_threads() == 2
        assert blas_threads() == before_blas
        with ThreadLimit(None):
            assert torch.get_num_threads() == 2
        with pytest.raises(RuntimeError, match="boom"), limit:
            raise RuntimeError("boom")
        assert torch.get_num_threads() == 2  # restored after an error too
        with pytest.raises(ValueError, match="num_threads must be >= 1"):
            ThreadLimit(0)
    finally:
        torch.set_num_threads(before_torch)


def test_predictor_runs_on_one_thread_and_restores(monkeypatch: pytest.MonkeyPatch) -> None:
    pred = make_sgan_predictor("eth", source="project")
    seen: list[int] = []
    real = NumpyGenerator.__call__

    def spy(self: NumpyGenerator, *args: object, **kw: object) -> np.ndarray:
        seen.append(torch.get_num_threads())
        return real(self, *args, **kw)  # type: ignore[arg-type]

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        monkeypatch.setattr(NumpyGenerator, "__call__", spy)
        pred.predict(_histories(np.random.default_rng(1), 4, pred.history_steps), dt_s=0.1,
                     horizon=8)
        assert seen == [1] and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def _gappy_histories(rng: np.random.Generator, n: int, H: int) -> np.ndarray:
    h = rng.normal(0.0, 3.0, (n, H, 2))
    for r in range(n):
        u = rng.random()
        if u < 0.3:  # a young track
            h[r, : int(rng.integers(0, H))] = np.nan
        elif u < 0.45:  # a track lost and found again
            gone = rng.random(H) < 0.3
            gone[-1] = False
            h[r, gone] = np.nan
        elif u < 0.5:  # one coordinate missing
            h[r, rng.random(H) < 0.3, int(rng.integers(0, 2))] = np.nan
            h[r, -1] = rng.normal(size=2)
    return h


@pytest.mark.parametrize("pad", ["cv", "repeat"])
def test_compiled_history_sampling_is_the_numpy_path_bit_for_bit(
    pad: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    import planners.sgan.predictor as predictor

    assert predictor._sample_compiled is not None  # numba is a dependency
    rng = np.random.default_rng(12)
    cases = [(_gappy_histories(rng, int(rng.integers(1, 20)), int(rng.integers(1, 35))), stride)
             for _ in range(150) for stride in (4.0, 2.5, 1.0)]
    fast = [predictor.sample_history(h, 8, stride, pad=pad) for h, stride in cases]
    monkeypatch.setattr(predictor, "_sample_compiled", None)  # the numpy path
    for (h, stride), got in zip(cases, fast, strict=True):
        ref = predictor.sample_history(h, 8, stride, pad=pad)
        np.testing.assert_array_equal(got, ref)
        assert got.shape == (h.shape[0], 8, 2)


def test_compiled_history_sampling_takes_read_only_histories() -> None:
    import planners.sgan.predictor as predictor

    h = _gappy_histories(np.random.default_rng(2), 5, 29)
    h.flags.writeable = False
    predictor.sample_history(h, 8, 4.0)
    kernel = predictor._sample_compiled
    assert kernel is not None
    assert all(not getattr(t, "readonly", False) for sig in kernel.signatures for t in sig)
