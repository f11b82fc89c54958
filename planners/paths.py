"""Where the shared, read-only data lives (never committed to this repository).

Every path is a setting: an explicit argument (CLI flag) wins, then an environment variable,
then ``../shared/...`` beside the repository (or beside the current directory) when it exists.
"""

from __future__ import annotations

import os
from pathlib import Path

_REPO_ROOT = Path(__file__).resolve().parents[1]

ENV_SHARED = "CROWDNAV_SHARED_ROOT"
ENV_DATASET = "CROWDNAV_DATASET_ROOT"
ENV_SGAN = "CROWDNAV_SGAN_ROOT"
ENV_BENCHMARKS = "CROWDNAV_BENCHMARKS_ROOT"


def shared_root() -> Path | None:
    """The ``shared/`` folder: ``$CROWDNAV_SHARED_ROOT``, else ``../shared`` if it exists."""
    env = os.environ.get(ENV_SHARED)
    if env:
        return Path(env)
    for base in (_REPO_ROOT, Path.cwd()):
        cand = base.parent / "shared"
        if cand.is_dir():
            return cand
    return None


def _resolve(explicit: str | Path | None, env: str, *parts: str) -> Path | None:
    if explicit is not None:
        return Path(explicit)
    if os.environ.get(env):
        return Path(os.environ[env])
    root = shared_root()
    if root is None:
        return None
    cand = root.joinpath(*parts)
    return cand if cand.exists() else None


def dataset_root(explicit: str | Path | None = None) -> Path | None:
    """ETH/UCY root holding ``raw/`` and ``sgan_splits/`` (``shared/datasets/eth_ucy``)."""
    return _resolve(explicit, ENV_DATASET, "datasets", "eth_ucy")


def sgan_models_root(explicit: str | Path | None = None) -> Path | None:
    """Official Social-GAN checkpoints (``shared/models/sgan``)."""
    return _resolve(explicit, ENV_SGAN, "models", "sgan")


def benchmarks_root(explicit: str | Path | None = None) -> Path | None:
    """G-MPC trial lists (``shared/benchmarks``)."""
    return _resolve(explicit, ENV_BENCHMARKS, "benchmarks")


def repo_root() -> Path:
    """The repository (or installed source) root."""
    return _REPO_ROOT
