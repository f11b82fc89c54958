"""``crowdnav train MODEL``: train the project's own models.

Each model is a module ``crowdnav.commands.train_<model>`` listed in :data:`TRAINERS`, with
``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``; a new model (e.g.
``rl``) is a new module plus one entry here.
"""

from __future__ import annotations

import argparse
import importlib
from types import ModuleType

# model name -> module implementing it
TRAINERS: dict[str, str] = {
    "predictor": "crowdnav.commands.train_predictor",
    "rl": "crowdnav.commands.train_rl",
    "conv": "crowdnav.commands.train_conv",
}


def _trainer(model: str) -> ModuleType:
    return importlib.import_module(TRAINERS[model])


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="model", metavar="MODEL", required=True)
    for model in TRAINERS:
        module = _trainer(model)
        p = sub.add_parser(model, help=module.HELP, description=module.__doc__)
        module.add_arguments(p)


def run(args: argparse.Namespace) -> int:
    return int(_trainer(args.model).run(args))
