"""Social-GAN (no pooling) trajectory predictor: model, predictor, training, evaluation.

``planners.sgan.predictor.make_sgan_predictor(scene)`` is the entry point for planners; it
loads the official checkpoint of the held-out scene when ``../shared/models/sgan`` is present,
else the project's own ``planners/checkpoints/predictor_{scene}.pt``. Importing this package does
not import torch; its submodules do.
"""
