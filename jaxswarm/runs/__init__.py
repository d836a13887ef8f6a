"""A training run on disk: its directory (one module reads and writes every file there),
orbax checkpoints, `jaxswarm.run` and the training curves."""
